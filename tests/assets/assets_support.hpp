// Shared helpers of the assets suites: where the real data is, items built from its
// layout, scratch dirs, and running poppler-utils.
#pragma once

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

#include "rar/dataset.hpp"

namespace rar::test {

namespace fs = std::filesystem;

// $RAR_DATA, else <source>/rar-data; empty when neither exists.
inline fs::path data_root() {
  if (const char* env = std::getenv("RAR_DATA"); env && *env && fs::exists(env)) return env;
  const fs::path local = fs::path(RAR_SOURCE_DIR) / "rar-data";
  return fs::exists(local) ? local : fs::path();
}

inline bool in_ci() {
  const char* ci = std::getenv("CI");
  return ci && std::string(ci) == "true";
}

// Skips the test without data, except in CI where missing data is a failure.
#define RAR_REQUIRE_DATA(root)                                                   \
  const std::filesystem::path root = ::rar::test::data_root();                   \
  if (root.empty()) {                                                            \
    if (::rar::test::in_ci()) FAIL() << "CI=true but no dataset (set RAR_DATA)"; \
    GTEST_SKIP() << "no dataset: set RAR_DATA or link <source>/rar-data";        \
  }

// An item as the dataset stage describes it, built straight from the official layout so
// these suites test assets alone: parts/<cat>/<name>/NN.obj, pdfs/<cat>/<name>/K.pdf.
inline Item layout_item(const fs::path& root, const std::string& category, const std::string& name,
                        int parts_ct) {
  Item item;
  item.category = category;
  item.name = name;
  item.parts_ct = parts_ct;
  for (int i = 0; i < parts_ct; ++i) {
    char file[16];
    std::snprintf(file, sizeof file, "%02d.obj", i);
    const fs::path p = root / "parts" / category / name / file;
    item.assets.meshes.push_back(fs::exists(p) ? p : fs::path());
    if (!fs::exists(p)) item.assets.missing_parts.push_back(i);
  }
  for (int k = 0;; ++k) {
    const fs::path p = root / "pdfs" / category / name / (std::to_string(k) + ".pdf");
    if (!fs::exists(p)) break;
    item.assets.manuals.push_back(p);
  }
  return item;
}

// A fresh, empty directory under the system temp dir, removed with the object.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag) {
    path_ = fs::temp_directory_path() / ("rar-assets-" + tag + "-" + std::to_string(::getpid()) +
                                         "-" + std::to_string(counter()++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  static int& counter() {
    static int c = 0;
    return c;
  }
  fs::path path_;
};

// Runs a shell command and returns its stdout; fails the test on a non-zero exit.
inline std::string run_command(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) {
    ADD_FAILURE() << "cannot run: " << cmd;
    return out;
  }
  std::array<char, 4096> buf;
  for (std::size_t n; (n = std::fread(buf.data(), 1, buf.size(), p)) > 0;)
    out.append(buf.data(), n);
  const int rc = ::pclose(p);
  EXPECT_EQ(rc, 0) << "command failed: " << cmd;
  return out;
}

inline std::string shell_quote(const fs::path& p) {
  std::string s = "'";
  for (char c : p.string()) s += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return s + "'";
}

}  // namespace rar::test
