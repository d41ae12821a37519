// Helpers shared by the test suites.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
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
