// fake-vlm-server: the test double as a process, for tools/bench-runner and manual runs.
//   fake-vlm-server [--delay-ms N] [--model NAME] [--port-file PATH] [--batch-polls-per-state N]
//                   [--threads N] [--max-in-flight N] [--window-requests N] [--window-tokens N]
//                   [--window-s S] [--retry-after-s S] [--no-retry-after]   (429 storms)
// Listens on 127.0.0.1 (ephemeral port), prints "listening on <base url>", and answers
// with the default answerer until SIGINT or SIGTERM.
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "fake_vlm_server.hpp"

int main(int argc, char** argv) {
  rar::test::FakeExpectations expect;
  double delay_ms = 0;
  std::string port_file;
  double fault_rate = 0, slow_s = 3;
  std::string fault_list = "429,500,drop,slow,truncated,html,empty-choices,length";
  unsigned seed = 1;
  int polls_per_state = 0;        // slow batch states (the Batch API, fake_vlm_server.hpp)
  rar::test::FakeRateLimit rate;  // 429 storms (fake_vlm_server.hpp)
  int threads = 64;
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
    else if (a == "--fault-rate")
      fault_rate = std::stod(value());
    else if (a == "--faults")
      fault_list = value();
    else if (a == "--seed")
      seed = static_cast<unsigned>(std::stoul(value()));
    else if (a == "--slow-s")
      slow_s = std::stod(value());
    else if (a == "--batch-polls-per-state")
      polls_per_state = std::stoi(value());
    else if (a == "--threads")
      threads = std::stoi(value());
    else if (a == "--max-in-flight")
      rate.max_in_flight = std::stoi(value());
    else if (a == "--no-retry-after")
      rate.retry_after = false;
    else if (a == "--retry-after-s")
      rate.retry_after_s = std::stod(value());
    else if (a == "--window-requests")
      rate.window_requests = std::stoi(value());
    else if (a == "--window-tokens")
      rate.window_tokens = std::stol(value());
    else if (a == "--window-s")
      rate.window_s = std::stod(value());
    else {
      std::cerr << "usage: fake-vlm-server [--delay-ms N] [--model NAME] [--port-file PATH]\n"
                   "         [--fault-rate R [--faults 429,500,drop,slow,truncated,html,"
                   "empty-choices,length,stream-error] [--seed N] [--slow-s S]]\n"
                   "         [--batch-polls-per-state N] [--threads N]\n"
                   "         [--max-in-flight N] [--window-requests N] [--window-tokens N]\n"
                   "         [--window-s S] [--retry-after-s S] [--no-retry-after]\n";
      return 2;
    }
  }
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);  // before the server threads start
  rar::test::FakeVlmServer server(expect, /*keep_alive=*/true, {}, threads);
  server.set_rate_limit(rate);
  server.set_delay(delay_ms / 1000.0);
  server.set_batch_faults({.polls_per_state = polls_per_state});
  if (fault_rate > 0) {
    std::vector<rar::test::FakeReply::Kind> kinds;
    std::stringstream list(fault_list);
    for (std::string name; std::getline(list, name, ',');) {
      bool known = false;
      for (int k = rar::test::FakeReply::kAnswer; k <= rar::test::FakeReply::kReasoningLength;
           ++k) {
        auto kind = static_cast<rar::test::FakeReply::Kind>(k);
        if (rar::test::FakeVlmServer::kind_name(kind) == name) {
          kinds.push_back(kind);
          known = true;
        }
      }
      if (!known) {
        std::cerr << "fake-vlm-server: unknown fault '" << name << "'\n";
        return 2;
      }
    }
    server.set_random_faults(fault_rate, kinds, seed, slow_s);
  }
  if (!port_file.empty()) std::ofstream(port_file) << server.port() << "\n";
  std::cout << "listening on " << server.base_url() << std::endl;
  int sig = 0;
  sigwait(&signals, &sig);
  std::cout << "served " << server.request_count() << " requests, " << server.invalid_count()
            << " refused, " << server.status_429_count() << " rate-limited (429)";
  for (const auto& [kind, n] : server.fault_counts()) std::cout << ", " << kind << " " << n;
  std::cout << std::endl;
  return 0;
}
