// End-to-end through the rar-eval binary on the real data: the dataset statistics of the
// foundation issue and the exact floor scores, plus exit codes for bad input.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "support.hpp"

using rar::test::rar_eval;

namespace {
std::string data_flag(const std::filesystem::path& d) { return "--data '" + d.string() + "' "; }
}  // namespace

TEST(Cli, DatasetStatsOnRealData) {
  RAR_REQUIRE_REAL_DATA(dir);
  auto r = rar_eval(data_flag(dir) + "dataset stats");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("| Items | 102 |"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("| Parts | 754 | 7.39 |"), std::string::npos);
  EXPECT_NE(r.out.find("| Connections | 1131 | 11.09 |"), std::string::npos);
  for (const char* row :
       {"| 1-5 | 33 |", "| 6-10 | 48 |", "| 11-15 | 19 |", "| 16+ | 2 |", "| Chair | 57 |",
        "| Part meshes missing | 22 |", "| Items with a missing mesh | 14 |"})
    EXPECT_NE(r.out.find(row), std::string::npos) << row;

  auto j = rar_eval(data_flag(dir) + "dataset stats --format json");
  ASSERT_EQ(j.exit_code, 0);
  auto doc = nlohmann::json::parse(j.out);
  EXPECT_EQ(doc["items"].size(), 102u);
  auto csv = rar_eval(data_flag(dir) + "dataset stats --format csv");
  EXPECT_NE(csv.out.find("dataset_by_parts,6-10,48"), std::string::npos) << csv.out;
}

TEST(Cli, FloorScoresOnRealData) {
  RAR_REQUIRE_REAL_DATA(dir);
  auto r = rar_eval(data_flag(dir) + "score --format json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto doc = nlohmann::json::parse(r.out);
  ASSERT_EQ(doc["methods"].size(), 3u);
  struct Expect {
    const char* name;
    double f1, p, r, exact, mcc;
    long tp, fp, fn;
  };
  // The figures rar-eval reports for the trivial floors on the 102 items (docs/METRICS.md).
  const Expect expected[] = {
      {"complete", 0.64485, 0.49788, 1.0, 3.0 / 102, 0.0, 1131, 1811, 0},
      {"chain", 0.33334, 0.42986, 0.28420, 2.0 / 102, -0.10105, 239, 413, 892},
      {"star", 0.42438, 0.54506, 0.36036, 6.0 / 102, 0.05172, 318, 334, 813},
  };
  for (std::size_t k = 0; k < 3; ++k) {
    const auto& m = doc["methods"][k];
    const auto& e = expected[k];
    SCOPED_TRACE(e.name);
    EXPECT_EQ(m["method"], e.name);
    const auto& o = m["overall"];
    EXPECT_EQ(o["items"], 102);
    EXPECT_NEAR(o["f1"].get<double>(), e.f1, 1e-5);
    EXPECT_NEAR(o["precision"].get<double>(), e.p, 1e-5);
    EXPECT_NEAR(o["recall"].get<double>(), e.r, 1e-5);
    EXPECT_NEAR(o["exact"].get<double>(), e.exact, 1e-12);
    EXPECT_NEAR(o["mcc"].get<double>(), e.mcc, 1e-5);
    EXPECT_EQ(o["tp"], e.tp);
    EXPECT_EQ(o["fp"], e.fp);
    EXPECT_EQ(o["fn"], e.fn);
  }
}

TEST(Cli, ScoresAPredictionsFileAndIsDeterministic) {
  RAR_REQUIRE_REAL_DATA(dir);
  rar::test::TempDir tmp;
  auto p = tmp.path() / "mine.jsonl";
  // Bench/applaro truth: (0,2) (0,3) (1,2) (1,3); predict two right, one wrong, one invalid.
  std::ofstream(p)
      << R"({"item": "Bench/applaro", "connections": [{"part1": 2, "part2": 0}, [1, 3], [0, 1], [0, 9]]})"
      << "\n";
  std::string args = data_flag(dir) + "score --items Bench/applaro --floors none -p " + p.string();
  auto a = rar_eval(args + " --out " + (tmp.path() / "o").string());
  ASSERT_EQ(a.exit_code, 0) << a.out;
  EXPECT_NE(a.out.find("| mine | 0.571 | 0.667 | 0.500 | 0.0% |"), std::string::npos) << a.out;
  EXPECT_NE(a.out.find("1 out-of-range"), std::string::npos) << a.out;
  auto b = rar_eval(args);
  auto strip_logs = [](const std::string& s) { return s.substr(s.find("### Main results")); };
  EXPECT_EQ(strip_logs(a.out), strip_logs(b.out));
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "o/tables.md"));
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "o/scores.json"));
}

TEST(Cli, ExitCodes) {
  rar::test::TempDir tmp;
  // Usage error: unknown subcommand / flag.
  EXPECT_EQ(rar_eval("no-such-command").exit_code, 2);
  EXPECT_EQ(rar_eval("score --no-such-flag").exit_code, 2);
  // Data error: a data dir without main_data.json, and a malformed one.
  auto r = rar_eval(data_flag(tmp.path()) + "dataset stats");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("main_data.json: not found"), std::string::npos) << r.out;
  std::ofstream(tmp.path() / "main_data.json") << "[{\"category\": \"Chair\",\n \"name\": 3}]";
  r = rar_eval(data_flag(tmp.path()) + "dataset stats");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.out.find("field 'name': expected a string"), std::string::npos) << r.out;
  // Global flags work after the subcommand too: the same data error, found through --data.
  r = rar_eval("dataset stats " + data_flag(tmp.path()));
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("field 'name': expected a string"), std::string::npos) << r.out;
  // Help teaches and exits 0.
  auto h = rar_eval("score --help");
  EXPECT_EQ(h.exit_code, 0);
  EXPECT_NE(h.out.find("predictions"), std::string::npos);
}

TEST(Cli, ValidateFlagsMissingAndCorruptFiles) {
  rar::test::TempDir tmp;
  auto root = tmp.path();
  std::filesystem::create_directories(root / "parts/Chair/x");
  std::filesystem::create_directories(root / "pdfs/Chair/x");
  std::ofstream(root / "parts/Chair/x/00.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  std::ofstream(root / "parts/Chair/x/01.obj") << "garbage\n";
  std::ofstream(root / "pdfs/Chair/x/0.pdf") << "%PDF-1.4\n truncated";
  std::ofstream(root / "main_data.json")
      << R"([{"category": "Chair", "name": "x", "parts_ct": 3, "connection_relation": [[0, 1]]}])";
  auto r = rar_eval(data_flag(root) + "dataset validate");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("Chair/x: part 1"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("truncated"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("Chair/x: part 2 mesh missing"), std::string::npos) << r.out;
}

TEST(Cli, ValidateRealData) {
  RAR_REQUIRE_REAL_DATA(dir);
  auto r = rar_eval(data_flag(dir) + "dataset validate");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("0 unreadable, 22 missing"), std::string::npos) << r.out;
  EXPECT_EQ(rar_eval(data_flag(dir) + "dataset validate --strict").exit_code, 3);
}
