// The TOML run-config reader: values become flag text; every error names file and line.
#include "rar/config.hpp"

#include <gtest/gtest.h>

#include "rar/dataset.hpp"

namespace {

using rar::parse_run_config;

std::string error_of(const std::string& text) {
  try {
    parse_run_config(text, "run.toml");
  } catch (const rar::DataError& e) {
    return e.what();
  }
  return "";
}

TEST(RunConfig, ValuesBecomeFlagTextInFileOrder) {
  auto cfg = parse_run_config(
      "model = \"gpt-4o\"\nk = [1, 3, 5]\ntemperature = 0.5\nno-cache = true\n"
      "concurrency = 16\n[prices.\"gpt-4o\"]\ninput_per_mtok = 2.5\noutput_per_mtok = 10\n",
      "run.toml");
  ASSERT_EQ(cfg.settings.size(), 5u);
  EXPECT_EQ(cfg.settings[0].key, "model");
  EXPECT_EQ(cfg.settings[0].value, "gpt-4o");
  EXPECT_EQ(cfg.settings[1].value, "1,3,5");
  EXPECT_EQ(cfg.settings[2].value, "0.5");
  EXPECT_TRUE(cfg.settings[3].is_bool);
  EXPECT_EQ(cfg.settings[3].value, "true");
  EXPECT_EQ(cfg.settings[4].line, 5);
  ASSERT_EQ(cfg.prices.count("gpt-4o"), 1u);
  EXPECT_DOUBLE_EQ(cfg.prices["gpt-4o"].input_per_mtok, 2.5);
  EXPECT_DOUBLE_EQ(cfg.prices["gpt-4o"].output_per_mtok, 10.0);
}

TEST(RunConfig, SyntaxErrorsNameFileLineAndColumn) {
  EXPECT_NE(error_of("model = \"gpt\nk = 3\n").find("run.toml:1:"), std::string::npos);
  EXPECT_NE(error_of("a = 1\nb = = 2\n").find("run.toml:2:"), std::string::npos);
}

TEST(RunConfig, ShapeErrorsNameTheKeyAndLine) {
  std::string e = error_of("model = \"m\"\n[retrieval]\nk = 3\n");
  EXPECT_NE(e.find("run.toml:2: retrieval"), std::string::npos) << e;
  e = error_of("k = [[1], 2]\n");
  EXPECT_NE(e.find("k: a list may hold only"), std::string::npos) << e;
  e = error_of("[prices.m]\ninput_per_mtok = -1\n");
  EXPECT_NE(e.find("run.toml:2: prices.m.input_per_mtok"), std::string::npos) << e;
  e = error_of("[prices.m]\ninput_per_mtok = \"2.5\"\n");
  EXPECT_NE(e.find("non-negative number"), std::string::npos) << e;
  e = error_of("[prices.m]\ninput = 2.5\n");
  EXPECT_NE(e.find("prices.m.input: unknown"), std::string::npos) << e;
  e = error_of("prices = 3\n");
  EXPECT_NE(e.find("prices: must be a table"), std::string::npos) << e;
  e = error_of("when = 1979-05-27\n");
  EXPECT_NE(e.find("when: must be a string"), std::string::npos) << e;
}

TEST(RunConfig, AMissingFileIsNamed) {
  try {
    rar::read_run_config("/nonexistent/run.toml");
    FAIL();
  } catch (const rar::DataError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/run.toml"), std::string::npos) << e.what();
  }
}

}  // namespace

namespace {

TEST(RunConfig, NonAsciiTextIsKeptInBasicStringsAndRefusedElsewhere) {
  auto cfg = rar::parse_run_config(
      "# r\xc3\xa9glages\nmodel = \"caf\xc3\xa9-\xe2\x9c\x93-\xf0\x9f\x98\x80\"\n", "run.toml");
  ASSERT_EQ(cfg.settings.size(), 1u);
  EXPECT_EQ(cfg.settings[0].value, "caf\xc3\xa9-\xe2\x9c\x93-\xf0\x9f\x98\x80");
  EXPECT_EQ(cfg.settings[0].line, 2);
  EXPECT_NE(error_of("-\xcc\x89\"\n").find("run.toml:1:2: a non-ASCII character outside"),
            std::string::npos);
  EXPECT_NE(error_of("model = 'caf\xc3\xa9'\n").find("run.toml:1:13: a non-ASCII character in"),
            std::string::npos);
  EXPECT_NE(error_of("model = \"caf\xff\"\n").find("run.toml:1:13: not UTF-8"), std::string::npos);
  // The two inputs with which fuzz_config found toml++'s undefined behaviour: errors, no UB
  // (the sanitizer build of tools/test.sh runs this suite).
  EXPECT_FALSE(error_of("-\xcc\x89\"\napi-@imamages\"]\n").empty());
  EXPECT_FALSE(error_of("k = [[1], {a = 2-26T0'''7:\xcd\xae"
                        "0'''7:32:0per\n")
                   .empty());
}

}  // namespace
