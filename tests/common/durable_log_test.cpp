// DurableLog: concurrent appends (group commit) keep every line whole and once.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "rar/util.hpp"
#include "support.hpp"

namespace {

TEST(DurableLog, ConcurrentAppendsKeepEveryLineWholeAndOnce) {
  rar::test::TempDir dir;
  const auto path = dir.path() / "log.jsonl";
  constexpr int kThreads = 16, kLines = 200;
  {
    rar::DurableLog log(path);
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t)
      threads.emplace_back([&log, t] {
        for (int i = 0; i < kLines; ++i)
          log.append("{\"thread\":" + std::to_string(t) + ",\"line\":" + std::to_string(i) +
                     ",\"pad\":\"" + std::string(100 + 37 * (i % 5), 'x') + "\"}");
      });
    for (auto& th : threads) th.join();
  }
  std::istringstream in(rar::read_file(path));
  std::set<std::pair<int, int>> seen;
  std::string line;
  int lines = 0;
  while (std::getline(in, line)) {
    ++lines;
    int t = -1, i = -1;
    ASSERT_EQ(std::sscanf(line.c_str(), "{\"thread\":%d,\"line\":%d,", &t, &i), 2) << line;
    EXPECT_EQ(line.back(), '}') << line;
    EXPECT_TRUE(seen.emplace(t, i).second) << "twice: " << line;
  }
  EXPECT_EQ(lines, kThreads * kLines);
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(kThreads * kLines));
}

TEST(DurableLog, AppendsToWhatIsThereAndNamesAFileItCannotOpen) {
  rar::test::TempDir dir;
  const auto path = dir.path() / "log.jsonl";
  { rar::DurableLog(path).append("first"); }
  { rar::DurableLog(path).append("second"); }
  EXPECT_EQ(rar::read_file(path), "first\nsecond\n");
  try {
    rar::DurableLog log(dir.path() / "no-such-dir" / "log.jsonl");
    FAIL() << "opened a file in a missing directory";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-dir/log.jsonl"), std::string::npos) << e.what();
  }
}

TEST(DurableLog, EndsALineTornByACrashBeforeAppending) {
  rar::test::TempDir dir;
  const auto path = dir.path() / "log.jsonl";
  { std::ofstream(path) << "{\"a\":1}\n{\"b\":"; }  // what kill -9 mid-write leaves
  { rar::DurableLog(path).append("{\"c\":3}"); }
  EXPECT_EQ(rar::read_file(path), "{\"a\":1}\n{\"b\":\n{\"c\":3}\n");
}

TEST(DefaultPromptsDir, EnvironmentFirstElseADirectoryThatHoldsTheTemplates) {
  ::setenv("RAR_PROMPTS_DIR", "/somewhere/prompts", 1);
  EXPECT_EQ(rar::default_prompts_dir(), "/somewhere/prompts");
  ::unsetenv("RAR_PROMPTS_DIR");
  // The test binary has no prompts/ beside it: the source tree's.
  EXPECT_TRUE(std::filesystem::exists(rar::default_prompts_dir() / "system.txt"))
      << rar::default_prompts_dir();
}

}  // namespace
