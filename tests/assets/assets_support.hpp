// Helpers of the assets suites on top of tests/support.hpp: the real dataset's items,
// and the stdout of poppler-utils.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <string>

#include "rar/dataset.hpp"
#include "support.hpp"

namespace rar::test {

// The real dataset, loaded once per test binary.
inline const Dataset& real_dataset(const std::filesystem::path& root) {
  static const std::unique_ptr<Dataset> ds = std::make_unique<Dataset>(Dataset::load(root));
  return *ds;
}

inline const Item& real_item(const std::filesystem::path& root, const std::string& id) {
  const Item* item = real_dataset(root).find(id);
  if (!item) throw std::runtime_error("item not in the dataset: " + id);
  return *item;
}

// Stdout of a shell command; fails the test on a non-zero exit.
inline std::string command_stdout(const std::string& cmd) {
  const CommandResult r = run_command(cmd + " 2>/dev/null");
  EXPECT_EQ(r.exit_code, 0) << "command failed: " << cmd << "\n" << r.out;
  return r.out;
}

inline std::string shell_quote(const std::filesystem::path& p) {
  std::string s = "'";
  for (char c : p.string()) s += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return s + "'";
}

}  // namespace rar::test
