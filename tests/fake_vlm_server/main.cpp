// fake-vlm-server: the test double as a process, for tools/bench-runner and manual runs.
//   fake-vlm-server [--delay-ms N] [--model NAME] [--port-file PATH]
// Listens on 127.0.0.1 (ephemeral port), prints "listening on <base url>", and answers
// with the default answerer until SIGINT or SIGTERM.
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <string>

#include "fake_vlm_server.hpp"

int main(int argc, char** argv) {
  rar::test::FakeExpectations expect;
  double delay_ms = 0;
  std::string port_file;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "fake-vlm-server: " << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--delay-ms")
      delay_ms = std::stod(value());
    else if (a == "--model")
      expect.model = value();
    else if (a == "--port-file")
      port_file = value();
    else {
      std::cerr << "usage: fake-vlm-server [--delay-ms N] [--model NAME] [--port-file PATH]\n";
      return 2;
    }
  }
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);  // before the server threads start
  rar::test::FakeVlmServer server(expect, /*keep_alive=*/true);
  server.set_delay(delay_ms / 1000.0);
  if (!port_file.empty()) std::ofstream(port_file) << server.port() << "\n";
  std::cout << "listening on " << server.base_url() << std::endl;
  int sig = 0;
  sigwait(&signals, &sig);
  std::cout << "served " << server.request_count() << " requests, " << server.invalid_count()
            << " refused" << std::endl;
  return 0;
}
