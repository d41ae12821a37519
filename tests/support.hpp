// Helpers shared by the test suites.
#pragma once

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>

namespace rar::test {

inline bool in_ci() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

// The real dataset root: $RAR_DATA, else <source>/rar-data (tools/fetch-data.sh).
// Empty when neither holds main_data.json.
inline std::filesystem::path real_data_dir() {
  if (const char* env = std::getenv("RAR_DATA"); env && *env) return env;
  std::filesystem::path p = std::filesystem::path(RAR_SOURCE_DIR) / "rar-data";
  return std::filesystem::exists(p / "main_data.json") ? p : std::filesystem::path{};
}

// Skips a test that needs the real data when it is absent; in CI (CI=true) that is a failure.
#define RAR_REQUIRE_REAL_DATA(dir)                                                             \
  auto dir = ::rar::test::real_data_dir();                                                     \
  if (dir.empty() || !std::filesystem::exists(dir / "main_data.json")) {                       \
    if (::rar::test::in_ci()) FAIL() << "real dataset missing in CI: run tools/fetch-data.sh"; \
    GTEST_SKIP() << "real dataset not found (set RAR_DATA or run tools/fetch-data.sh)";        \
  }

// A fresh temporary directory removed at scope exit.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "rar-test-XXXXXX").string();
    path_ = mkdtemp(tmpl.data());
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// A TCP port on 127.0.0.1 that refuses connections for as long as this object lives: a
// socket bound to it (without SO_REUSEADDR) and never listened on. A connection to it is
// refused at once (ECONNREFUSED: no socket listens there), no other socket can bind the port
// meanwhile, and the kernel hands it out neither to bind(port 0) nor as a client's local
// port. A port that was merely released (a server stopped) can be taken at once by a
// server of a test running in parallel (ctest -j), which then answers instead.
class DeadPort {
 public:
  DeadPort() {
    fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    socklen_t len = sizeof addr;
    if (fd_ < 0 || ::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
      if (fd_ >= 0) ::close(fd_);
      throw std::runtime_error("DeadPort: cannot bind a socket on 127.0.0.1");
    }
    port_ = ntohs(addr.sin_port);
  }
  ~DeadPort() { ::close(fd_); }
  DeadPort(const DeadPort&) = delete;
  DeadPort& operator=(const DeadPort&) = delete;

  int port() const { return port_; }
  // http://127.0.0.1:<port><path>, e.g. a base URL "http://127.0.0.1:<port>/v1".
  std::string url(const std::string& path = "/v1") const {
    return "http://127.0.0.1:" + std::to_string(port_) + path;
  }

 private:
  int fd_ = -1;
  int port_ = 0;
};

struct CommandResult {
  int exit_code = -1;
  std::string out;  // stdout and stderr interleaved
};

// Runs a shell command line and captures its output (stderr merged).
inline CommandResult run_command(const std::string& cmd) {
  CommandResult r;
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) return r;
  std::array<char, 4096> buf;
  std::size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) r.out.append(buf.data(), n);
  int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// Runs the rar-eval binary under test with the given arguments.
inline CommandResult rar_eval(const std::string& args) {
  return run_command(std::string("'") + RAR_EVAL_BIN + "' " + args);
}

}  // namespace rar::test
