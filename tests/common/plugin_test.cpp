// The plugin loader: a good plugin is loaded once and its table returned; a missing, broken
// or stale one is refused with an error naming the command, the purpose and each path tried.
#include "rar/plugin.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

namespace {

struct TestTable {
  static constexpr int kAbi = 7;
  rar::plugin::PluginHeader header;
  int (*answer)();
};

struct StaleTable {
  static constexpr int kAbi = 8;
  rar::plugin::PluginHeader header;
  int (*answer)();
};

// A directory of this test process's own, given to the loader as $RAR_PLUGIN_DIR.
class PluginLoader : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("rar-plugin-test-" + std::to_string(getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
    setenv("RAR_PLUGIN_DIR", dir_.c_str(), 1);
    rar::plugin::set_command("run");
  }
  void TearDown() override {
    unsetenv("RAR_PLUGIN_DIR");
    std::filesystem::remove_all(dir_);
  }
  std::string error_of(const std::string& file, const char* entry = "rar_test_plugin") {
    try {
      rar::plugin::load<TestTable>(file, entry, "testing the loader");
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  }
  std::filesystem::path dir_;
};

TEST_F(PluginLoader, LoadsTheTableOnceAndCallsIt) {
  std::filesystem::copy_file(RAR_TEST_PLUGIN_PATH, dir_ / "librar_test_good.so");
  const TestTable& table =
      rar::plugin::load<TestTable>("librar_test_good.so", "rar_test_plugin", "testing the loader");
  EXPECT_EQ(table.answer(), 42);
  EXPECT_EQ(&rar::plugin::load<TestTable>("librar_test_good.so", "rar_test_plugin", "again"),
            &table);
}

TEST_F(PluginLoader, MissingFileNamesFileCommandAndPaths) {
  const std::string error = error_of("librar_test_missing.so");
  EXPECT_NE(error.find("rar-eval run: testing the loader needs the plugin librar_test_missing.so"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find((dir_ / "librar_test_missing.so").string() + ": no such file"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("RAR_PLUGIN_DIR"), std::string::npos) << error;
}

TEST_F(PluginLoader, BrokenFileGivesDlopensReason) {
  std::ofstream(dir_ / "librar_test_broken.so") << "not a shared object\n";
  const std::string error = error_of("librar_test_broken.so");
  EXPECT_NE(error.find("rar-eval run:"), std::string::npos) << error;
  EXPECT_NE(error.find((dir_ / "librar_test_broken.so").string() + ": "), std::string::npos)
      << error;
  EXPECT_EQ(error.find((dir_ / "librar_test_broken.so").string() + ": no such file"),
            std::string::npos)
      << error;
}

TEST_F(PluginLoader, MissingEntryIsNamed) {
  std::filesystem::copy_file(RAR_TEST_PLUGIN_PATH, dir_ / "librar_test_noentry.so");
  const std::string error = error_of("librar_test_noentry.so", "rar_no_such_entry");
  EXPECT_NE(error.find("no entry function rar_no_such_entry"), std::string::npos) << error;
}

TEST_F(PluginLoader, StaleTableIsRefused) {
  std::filesystem::copy_file(RAR_TEST_PLUGIN_PATH, dir_ / "librar_test_stale.so");
  try {
    rar::plugin::load<StaleTable>("librar_test_stale.so", "rar_test_plugin", "a newer table");
    FAIL() << "a table of ABI 7 was accepted as ABI 8";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("built for another rar-eval (table ABI 7"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
