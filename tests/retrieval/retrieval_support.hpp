// Helpers of the retrieval suites: where the CLIP vocabulary and python3-torch are.
#pragma once

#include <cstdlib>
#include <filesystem>

#include "support.hpp"

namespace rar::test {

// $RAR_CLIP_VOCAB, else the shared copy beside the repository (../shared/clip or, from a
// worktree, ../../shared/clip), else <source>/rar-clip. Empty when none exists.
inline std::filesystem::path clip_vocab_for_tests() {
  if (const char* env = std::getenv("RAR_CLIP_VOCAB"); env && *env) return env;
  const std::filesystem::path src = RAR_SOURCE_DIR;
  for (const auto& p : {src / "../shared/clip", src / "../../shared/clip", src / "rar-clip"})
    if (std::filesystem::exists(p / "bpe_simple_vocab_16e6.txt.gz"))
      return p / "bpe_simple_vocab_16e6.txt.gz";
  return {};
}

#define RAR_REQUIRE_CLIP_VOCAB(var)                                                          \
  const auto var = ::rar::test::clip_vocab_for_tests();                                      \
  if (var.empty()) {                                                                         \
    if (::rar::test::in_ci()) FAIL() << "CLIP vocabulary missing in CI: set RAR_CLIP_VOCAB"; \
    GTEST_SKIP() << "CLIP vocabulary not found (set RAR_CLIP_VOCAB)";                        \
  }

// Debian's python3-torch lives in /usr/bin/python3 (not a virtualenv's python). Only
// looked up, not imported: importing torch takes seconds.
inline bool have_python_torch() {
  return run_command(
             "/usr/bin/python3 -c 'import importlib.util as u, sys; "
             "sys.exit(not (u.find_spec(\"torch\") and u.find_spec(\"numpy\")))'")
             .exit_code == 0;
}

#define RAR_REQUIRE_PYTHON_TORCH()                                                             \
  if (!::rar::test::have_python_torch()) {                                                     \
    if (::rar::test::in_ci()) FAIL() << "python3-torch missing in CI (tools/install-deps.sh)"; \
    GTEST_SKIP() << "/usr/bin/python3 with torch and numpy not found (python3-torch)";         \
  }

}  // namespace rar::test
