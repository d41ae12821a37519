// rar-eval report end to end on the real data: the CI regression gate on the offline
// predictors against data/baselines/offline.json, a planted drop that trips it, and the
// report files (deterministic, plots linked and present).
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "support.hpp"

using rar::test::rar_eval;
using rar::test::TempDir;

namespace {

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::string q(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

const std::filesystem::path kBaseline =
    std::filesystem::path(RAR_SOURCE_DIR) / "data/baselines/offline.json";

// The offline predictors the committed baseline covers (its rows minus nothing else).
std::string baseline_methods() {
  auto j = nlohmann::json::parse(slurp(kBaseline));
  std::vector<std::string> names;
  for (const auto& c : j["cells"]) {
    std::string row = c["row"];
    if (std::find(names.begin(), names.end(), row) == names.end()) names.push_back(row);
  }
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ",") + n;
  return out;
}

}  // namespace

// The project's own CI gate: the offline predictors must not fall below the committed
// baseline. Reproduce the baseline with the command in docs/METRICS.md.
TEST(ReportCli, OfflinePredictorsPassTheCommittedBaselineGate) {
  RAR_REQUIRE_REAL_DATA(data);
  TempDir out;
  auto r = rar_eval("--data " + q(data) + " -q report --floors " + baseline_methods() +
                    " --resamples 200 --out " + q(out.path()) + " --baseline " + q(kBaseline) +
                    " --max-drop 0.01");
  EXPECT_EQ(r.exit_code, 0) << r.out;
}

TEST(ReportCli, GateTripsOnAPlantedDropAndNamesTheCell) {
  RAR_REQUIRE_REAL_DATA(data);
  TempDir dir;
  // "mine" predicts the complete graph on every item; its baseline is written from that.
  auto ds = nlohmann::json::parse(slurp(data / "main_data.json"));
  std::string good, bad;
  for (const auto& it : ds) {
    std::string id = it["category"].get<std::string>() + "/" + it["name"].get<std::string>();
    int n = it["parts_ct"];
    nlohmann::json all = nlohmann::json::array();
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j) all.push_back({i, j});
    good += nlohmann::json{{"item", id}, {"connections", all}}.dump() + "\n";
    // The planted drop: the chairs get an empty prediction.
    bool chair = it["category"] == "Chair";
    bad += nlohmann::json{{"item", id}, {"connections", chair ? nlohmann::json::array() : all}}
               .dump() +
           "\n";
  }
  std::filesystem::create_directories(dir.path() / "good");
  std::filesystem::create_directories(dir.path() / "bad");
  std::ofstream(dir.path() / "good/mine.jsonl") << good;
  std::ofstream(dir.path() / "bad/mine.jsonl") << bad;
  const auto base = dir.path() / "base.json";
  auto w = rar_eval("--data " + q(data) + " -q report --floors chain --resamples 100 -r " +
                    q(dir.path() / "good/mine.jsonl") + " --out " + q(dir.path() / "o1") +
                    " --write-baseline " + q(base));
  ASSERT_EQ(w.exit_code, 0) << w.out;
  ASSERT_TRUE(std::filesystem::exists(base));

  auto pass = rar_eval("--data " + q(data) + " -q report --floors chain --resamples 100 -r " +
                       q(dir.path() / "good/mine.jsonl") + " --out " + q(dir.path() / "o2") +
                       " --baseline " + q(base) + " --max-drop 0.01");
  EXPECT_EQ(pass.exit_code, 0) << pass.out;

  auto fail = rar_eval("--data " + q(data) + " -q report --floors chain --resamples 100 -r " +
                       q(dir.path() / "bad/mine.jsonl") + " --out " + q(dir.path() / "o3") +
                       " --baseline " + q(base) + " --max-drop 0.01");
  EXPECT_EQ(fail.exit_code, 1) << fail.out;
  EXPECT_NE(fail.out.find("table 'main_results', method 'mine', f1:"), std::string::npos)
      << fail.out;
  EXPECT_NE(fail.out.find("table 'by_category', method 'mine', Chair:"), std::string::npos)
      << fail.out;
  EXPECT_NE(fail.out.find("allowed drop 0.0100"), std::string::npos) << fail.out;
  EXPECT_EQ(fail.out.find("method 'chain'"), std::string::npos) << "the floor did not move";
  EXPECT_EQ(fail.out.find("'Table'"), std::string::npos) << "tables kept their predictions";
  // The report is still written when the gate fails.
  EXPECT_TRUE(std::filesystem::exists(dir.path() / "o3/report.md"));
}

TEST(ReportCli, ReportFilesAreCompleteAndDeterministic) {
  RAR_REQUIRE_REAL_DATA(data);
  TempDir dir;
  // Bench/applaro gets its true edges, Chair/agam only the first of its m true edges.
  auto ds = nlohmann::json::parse(slurp(data / "main_data.json"));
  nlohmann::json applaro, agam;
  for (const auto& it : ds) {
    if (it["category"] == "Bench" && it["name"] == "applaro") applaro = it["connection_relation"];
    if (it["category"] == "Chair" && it["name"] == "agam") agam = it["connection_relation"];
  }
  ASSERT_FALSE(applaro.empty());
  ASSERT_FALSE(agam.empty());
  const double m = static_cast<double>(agam.size());
  std::ofstream(dir.path() / "few.jsonl")
      << nlohmann::json{{"item", "Bench/applaro"}, {"connections", applaro}}.dump() << "\n"
      << nlohmann::json{{"item", "Chair/agam"}, {"connections", {agam[0]}}}.dump() << "\n";
  std::string args = "--data " + q(data) + " -q report --resamples 300 -r " +
                     q(dir.path() / "few.jsonl") + " --out ";
  auto a = rar_eval(args + q(dir.path() / "a"));
  auto b = rar_eval(args + q(dir.path() / "b"));
  ASSERT_EQ(a.exit_code, 0) << a.out;
  ASSERT_EQ(b.exit_code, 0) << b.out;
  std::string md = slurp(dir.path() / "a/report.md");
  EXPECT_NE(md.find("Items: 2."), std::string::npos) << "the report covers the run's items";
  for (const char* png : {"f1_by_parts.png", "f1_by_category.png", "precision_recall.png"}) {
    EXPECT_NE(md.find(std::string("](") + png + ")"), std::string::npos) << png;
    EXPECT_EQ(slurp(dir.path() / "a" / png), slurp(dir.path() / "b" / png)) << png;
  }
  for (const char* f : {"report.md", "report.csv", "numbers.csv", "report.json"})
    EXPECT_EQ(slurp(dir.path() / "a" / f), slurp(dir.path() / "b" / f)) << f;
  auto j = nlohmann::json::parse(slurp(dir.path() / "a/report.json"));
  EXPECT_EQ(j["format_version"], 1);
  ASSERT_EQ(j["methods"].size(), 4u);  // few + three floors
  EXPECT_EQ(j["methods"][0]["config"], "few");
  EXPECT_DOUBLE_EQ(j["methods"][0]["overall"]["f1"].get<double>(),
                   (1.0 + 2 * (1 / m) / (1 + 1 / m)) / 2);
}

TEST(ReportCli, HelpSaysTheGateExitCode) {
  auto r = rar_eval("report --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("exits with code 1"), std::string::npos) << r.out;
}

TEST(ReportCli, MissingResultsIsADataError) {
  RAR_REQUIRE_REAL_DATA(data);
  TempDir dir;
  auto r = rar_eval("--data " + q(data) + " report -r " + q(dir.path() / "nope") + " --out " +
                    q(dir.path() / "o"));
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("nope"), std::string::npos) << r.out;
}
