// rar-eval report end to end on the real data: the CI regression gate on the offline
// predictors against data/baselines/offline.json, a planted drop that trips it, and the
// report files (deterministic, plots linked and present).
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "fixture_dataset.hpp"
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

// The project's own CI gate: the offline predictors must reproduce the committed baseline
// within 0.01 either way (they are deterministic: a rise is an inflating change, not an
// improvement). Reproduce the baseline with the command in docs/METRICS.md. The mesh
// distances and shape features are computed in a work dir of this test's own, never read
// from a cache another build or test left.
TEST(ReportCli, OfflinePredictorsPassTheCommittedBaselineGate) {
  RAR_REQUIRE_REAL_DATA(data);
  TempDir out, work;
  const std::string report = "--data " + q(data) + " --work " + q(work.path()) +
                             " -q report --floors " + baseline_methods() +
                             " --resamples 200 --out " + q(out.path()) +
                             " --max-drop 0.01 --baseline ";
  auto r = rar_eval(report + q(kBaseline));
  EXPECT_EQ(r.exit_code, 0) << r.out;

  // The same figures against a baseline 0.05 lower everywhere, as if it had been written
  // before a bug inflated them: every cell fails, as above the baseline.
  auto j = nlohmann::json::parse(slurp(kBaseline));
  for (auto& c : j["cells"]) c["value"] = c["value"].get<double>() - 0.05;
  const auto lowered = out.path() / "lowered.json";
  std::ofstream(lowered) << j.dump(1);
  auto inflated = rar_eval(report + q(lowered));
  EXPECT_EQ(inflated.exit_code, 1) << inflated.out;
  EXPECT_NE(inflated.out.find("gate: FAILED, " + std::to_string(j["cells"].size()) + " of " +
                              std::to_string(j["cells"].size()) + " baseline cells"),
            std::string::npos)
      << inflated.out;
  EXPECT_NE(inflated.out.find("above the baseline"), std::string::npos) << inflated.out;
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
  EXPECT_EQ(j["format_version"], 2);   // 2: table cells are numbers
  ASSERT_EQ(j["methods"].size(), 4u);  // few + three floors
  EXPECT_EQ(j["methods"][0]["config"], "few");
  EXPECT_DOUBLE_EQ(j["methods"][0]["overall"]["f1"].get<double>(),
                   (1.0 + 2 * (1 / m) / (1 + 1 / m)) / 2);
}

namespace {

using Edge = std::pair<int, int>;

// The ground truth of the real data, by item id, and the ids in dataset order.
struct Truth {
  std::vector<std::string> ids;
  std::map<std::string, std::set<Edge>> edges;
  std::map<std::string, int> parts;
};
Truth truth_of(const std::filesystem::path& data) {
  Truth t;
  for (const auto& it : nlohmann::json::parse(slurp(data / "main_data.json"))) {
    std::string id = it["category"].get<std::string>() + "/" + it["name"].get<std::string>();
    t.ids.push_back(id);
    t.parts[id] = it["parts_ct"];
    for (const auto& c : it["connection_relation"]) {
      int a = c[0], b = c[1];
      t.edges[id].insert({std::min(a, b), std::max(a, b)});
    }
  }
  return t;
}

// F1 of one item from its definition: P = TP / |predicted|, R = TP / |true|, F1 = 2PR/(P+R)
// (0 when nothing is predicted or nothing is right). Written here, not taken from rar::.
double hand_f1(const std::set<Edge>& predicted, const std::set<Edge>& truth) {
  double tp = 0;
  for (const auto& e : predicted) tp += truth.count(e);
  if (predicted.empty() || tp == 0) return 0;
  const double p = tp / predicted.size(), r = tp / truth.size();
  return 2 * p * r / (p + r);
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s / v.size();
}

// A runner results line ({"type": "item", ...}, src/runner/runner.cpp run_one), whose stored
// metrics lie (the report must rescore the edges).
std::string item_line(const std::string& config, const std::string& id, const std::string& status,
                      const std::set<Edge>& edges) {
  nlohmann::json e = nlohmann::json::array();
  for (const auto& [a, b] : edges) e.push_back({a, b});
  nlohmann::json j = {{"type", "item"},   {"version", 1},
                      {"config", config}, {"method", config},
                      {"item", id},       {"category", id.substr(0, id.find('/'))},
                      {"status", status}, {"reason", status == "ok" ? "" : "HTTP 500: planted"},
                      {"edges", e},       {"metrics", {{"f1", 1.0}}}};
  return j.dump() + "\n";
}

const nlohmann::json* method_of(const nlohmann::json& report, const std::string& config) {
  for (const auto& m : report["methods"])
    if (m["config"] == config) return &m;
  return nullptr;
}

// The cell of the report.json table `id` in the row whose first column is `row`.
// A table cell of report.json as it is there: a count is a JSON number, not its text.
nlohmann::json table_cell(const nlohmann::json& report, const std::string& id,
                          const std::string& first_column, const std::string& row,
                          const std::string& column) {
  for (const auto& t : report["tables"]) {
    if (t["id"] != id) continue;
    for (const auto& r : t["rows"])
      if (r.value(first_column, "") == row)
        return r.contains(column) ? r[column] : nlohmann::json("<no column " + column + ">");
  }
  return "<no row " + row + " in " + id + ">";
}

const nlohmann::json* paired_of(const nlohmann::json& report, const std::string& a,
                                const std::string& b, const std::string& metric) {
  for (const auto& p : report["paired"])
    if (p["a"] == a && p["b"] == b && p["metric"] == metric) return &p;
  return nullptr;
}

}  // namespace

// Two runs over different items of the real data: A on 3 items, B on 5, 2 of them shared,
// both with a config "zero-shot". Each method must be scored on what it was run on (the
// defect: A was scored over the union of 6, its 3 unrun items as empty predictions), B's
// label must say its run, and the paired test must be on the 2 shared items. The expected
// figures are computed here from the edges and the ground truth.
TEST(ReportCli, TwoRunsOverDifferentItemsEachScoredOnItsOwn) {
  RAR_REQUIRE_REAL_DATA(data);
  const Truth truth = truth_of(data);
  std::vector<std::string> ids;  // six items with >= 3 connections, in dataset order
  for (const auto& id : truth.ids)
    if (truth.edges.at(id).size() >= 3 && ids.size() < 6) ids.push_back(id);
  ASSERT_EQ(ids.size(), 6u);
  const std::vector<std::string> a_items(ids.begin(), ids.begin() + 3);  // ids 0-2
  const std::vector<std::string> b_items(ids.begin() + 1, ids.end());    // ids 1-5
  const std::vector<std::string> shared{ids[1], ids[2]};
  const std::string b_failed = ids[5];  // only B has it; its status is api_error

  // A: the true edges but the last, plus one false pair. B: the first true edge plus the
  // false pair.
  auto false_pair = [&](const std::string& id) {
    for (int i = 0; i < truth.parts.at(id); ++i)
      for (int j = i + 1; j < truth.parts.at(id); ++j)
        if (!truth.edges.at(id).count({i, j})) return Edge{i, j};
    return Edge{0, 0};
  };
  std::map<std::string, std::set<Edge>> pred_a, pred_b;
  for (const auto& id : a_items) {
    pred_a[id] = truth.edges.at(id);
    pred_a[id].erase(std::prev(pred_a[id].end()));
    pred_a[id].insert(false_pair(id));
  }
  for (const auto& id : b_items) pred_b[id] = {*truth.edges.at(id).begin(), false_pair(id)};

  TempDir dir;
  std::filesystem::create_directories(dir.path() / "runA");
  std::filesystem::create_directories(dir.path() / "runB");
  {
    std::ofstream a(dir.path() / "runA/results.jsonl");
    a << R"({"type": "run", "version": 1, "started_at": "2024-01-01T00:00:00Z"})"
      << "\n";
    for (const auto& id : a_items) a << item_line("zero-shot", id, "ok", pred_a[id]);
    std::ofstream b(dir.path() / "runB/results.jsonl");
    b << R"({"type": "run", "version": 1, "started_at": "2024-01-02T00:00:00Z"})"
      << "\n";
    for (const auto& id : b_items)
      b << item_line("zero-shot", id, id == b_failed ? "api_error" : "ok", pred_b[id]);
  }

  // The figures by hand: per item, then macro means over the right item sets.
  auto f1s = [&](const std::map<std::string, std::set<Edge>>& pred,
                 const std::vector<std::string>& items, const std::string& failed = "") {
    std::vector<double> v;
    for (const auto& id : items)
      v.push_back(id == failed ? 0.0 : hand_f1(pred.at(id), truth.edges.at(id)));
    return v;
  };
  const std::vector<double> a_own = f1s(pred_a, a_items), b_own = f1s(pred_b, b_items, b_failed);
  const std::vector<double> a_shared = f1s(pred_a, shared), b_shared = f1s(pred_b, shared);
  for (double f : a_own) ASSERT_GT(f, 0.0);  // every item of A counts
  const std::string label_b = "zero-shot [runB]";

  auto report = [&](const std::string& flags, const std::string& out) {
    auto r = rar_eval("--data " + q(data) + " -q report --floors complete --resamples 200 -r " +
                      q(dir.path() / "runA") + " -r " + q(dir.path() / "runB") + flags + " --out " +
                      q(dir.path() / out));
    EXPECT_EQ(r.exit_code, 0) << r.out;
    return nlohmann::json::parse(slurp(dir.path() / out / "report.json"));
  };

  {  // Default: --item-set own.
    const auto j = report("", "own");
    EXPECT_EQ(j["item_set"], "own");
    EXPECT_EQ(j["items"], 6);  // the union of the runs' items
    const auto* a = method_of(j, "zero-shot");
    const auto* b = method_of(j, label_b);
    ASSERT_TRUE(a && b) << j["methods"].dump();
    EXPECT_EQ((*b)["source"], "runB");
    EXPECT_EQ((*a)["overall"]["items"], 3);
    EXPECT_NEAR((*a)["overall"]["f1"].get<double>(), mean(a_own), 1e-12);
    EXPECT_EQ((*b)["overall"]["items"], 5);
    EXPECT_NEAR((*b)["overall"]["f1"].get<double>(), mean(b_own), 1e-12);
    EXPECT_EQ((*b)["failed_items"], nlohmann::json::array({b_failed}));
    EXPECT_EQ(table_cell(j, "main_results", "Method", "zero-shot", "Items"), 3);
    // A figure's cell is its estimate and interval as numbers, the method's own figure.
    const auto f1 = table_cell(j, "main_results", "Method", "zero-shot", "F1 [95% CI]");
    ASSERT_TRUE(f1.is_object()) << f1.dump();
    EXPECT_NEAR(f1["estimate"].get<double>(), mean(a_own), 1e-12);
    EXPECT_LE(f1["low"].get<double>(), f1["estimate"].get<double>());
    EXPECT_GE(f1["high"].get<double>(), f1["estimate"].get<double>());
    EXPECT_EQ(table_cell(j, "main_results", "Method", "zero-shot", "Failed"), 0);
    EXPECT_EQ(table_cell(j, "main_results", "Method", label_b, "Items"), 5);
    EXPECT_EQ(table_cell(j, "main_results", "Method", label_b, "Failed"), 1);
    EXPECT_EQ(table_cell(j, "main_results", "Method", "complete", "Items"), 6);
    EXPECT_EQ(table_cell(j, "main_results", "Method", "zero-shot", "Missing"),
              "<no column Missing>");
    // The paired test is on the 2 shared items, and says so.
    const auto* p = paired_of(j, "zero-shot", label_b, "f1");
    ASSERT_TRUE(p);
    EXPECT_EQ((*p)["items"], 2);
    EXPECT_NEAR((*p)["mean_a"].get<double>(), mean(a_shared), 1e-12);
    EXPECT_NEAR((*p)["mean_b"].get<double>(), mean(b_shared), 1e-12);
    EXPECT_NEAR((*p)["difference"]["estimate"].get<double>(), mean(a_shared) - mean(b_shared),
                1e-12);
    bool row = false;
    for (const auto& t : j["tables"])
      if (t["id"] == "paired_tests")
        for (const auto& r : t["rows"])
          if (r["A"] == "zero-shot" && r["B"] == label_b && r["Metric"] == "F1") {
            row = true;
            EXPECT_EQ(r["Items"], 2);  // a number, not its text
          }
    EXPECT_TRUE(row);
    EXPECT_EQ((*paired_of(j, "zero-shot", "complete", "f1"))["items"], 3);
    EXPECT_EQ((*paired_of(j, label_b, "complete", "f1"))["items"], 5);
    const std::string md = slurp(dir.path() / "own/report.md");
    EXPECT_NE(md.find("Item set: own"), std::string::npos);
    EXPECT_NE(md.find("| " + label_b + " | 5 |"), std::string::npos) << md;
  }
  {  // --item-set intersection: everyone on the 2 shared items, the floor too.
    const auto j = report(" --item-set intersection", "intersection");
    EXPECT_EQ(j["item_set"], "intersection");
    EXPECT_EQ(j["items"], 2);
    for (const std::string m : {"zero-shot", "zero-shot [runB]", "complete"})
      EXPECT_EQ((*method_of(j, m))["overall"]["items"], 2) << m;
    EXPECT_NEAR((*method_of(j, "zero-shot"))["overall"]["f1"].get<double>(), mean(a_shared), 1e-12);
    EXPECT_NEAR((*method_of(j, label_b))["overall"]["f1"].get<double>(), mean(b_shared), 1e-12);
    EXPECT_EQ(table_cell(j, "main_results", "Method", label_b, "Failed"), 0);
    EXPECT_EQ((*paired_of(j, "zero-shot", label_b, "f1"))["items"], 2);
    EXPECT_NE(slurp(dir.path() / "intersection/report.md").find("Item set: intersection"),
              std::string::npos);
  }
  {  // --item-set union: everyone on all 6; what a run lacks is empty and counted Missing.
    const auto j = report(" --item-set union", "union");
    EXPECT_EQ(j["item_set"], "union");
    EXPECT_EQ(j["items"], 6);
    const auto* a = method_of(j, "zero-shot");
    const auto* b = method_of(j, label_b);
    ASSERT_TRUE(a && b);
    EXPECT_EQ((*a)["overall"]["items"], 6);
    EXPECT_NEAR((*a)["overall"]["f1"].get<double>(), (a_own[0] + a_own[1] + a_own[2]) / 6, 1e-12);
    EXPECT_EQ((*b)["overall"]["items"], 6);
    EXPECT_NEAR((*b)["overall"]["f1"].get<double>(), mean(b_own) * 5 / 6, 1e-12);
    EXPECT_EQ(table_cell(j, "main_results", "Method", "zero-shot", "Missing"), 3);
    EXPECT_EQ(table_cell(j, "main_results", "Method", "zero-shot", "Failed"), 0);
    EXPECT_EQ(table_cell(j, "main_results", "Method", label_b, "Missing"), 1);
    EXPECT_EQ(table_cell(j, "main_results", "Method", label_b, "Failed"), 1);
    EXPECT_EQ(table_cell(j, "main_results", "Method", "complete", "Missing"), 0);
    EXPECT_EQ(table_cell(j, "missing_items", "Method", "zero-shot", "Missing"), 3);
    // Missing items are never paired: still the 2 shared items.
    EXPECT_EQ((*paired_of(j, "zero-shot", label_b, "f1"))["items"], 2);
    EXPECT_NEAR((*paired_of(j, "zero-shot", label_b, "f1"))["mean_a"].get<double>(), mean(a_shared),
                1e-12);
    EXPECT_NE(slurp(dir.path() / "union/report.md").find("Item set: union"), std::string::npos);
  }
  auto bad = rar_eval("--data " + q(data) + " report --item-set everything -r " +
                      q(dir.path() / "runA") + " --out " + q(dir.path() / "bad"));
  EXPECT_EQ(bad.exit_code, 2) << bad.out;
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

// An empty results dir is an error that says so (exit 3), for report as for view, not a
// report of the floors alone.
TEST(ReportCli, AnEmptyResultsDirIsAnErrorSayingSo) {
  rar::test::FixtureDataset fx;
  TempDir dir;
  const std::filesystem::path empty = dir.path() / "empty";
  rar::test::write_text(empty / "results.jsonl", "");
  const std::string global = "--data " + q(fx.root()) + " --work " + q(dir.path() / "work") + " ";
  auto r = rar_eval(global + "report -r " + q(empty) + " --resamples 10 --out " +
                    q(dir.path() / "report"));
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find(empty.string() + ": no item lines: the results dir is empty"),
            std::string::npos)
      << r.out;
  EXPECT_EQ(r.out.find("floors only"), std::string::npos) << r.out;
  auto v = rar_eval(global + "view " + q(empty) + " --out " + q(dir.path() / "site"));
  EXPECT_EQ(v.exit_code, 3) << v.out;
  EXPECT_NE(v.out.find(empty.string() + ": no item lines: the results dir is empty"),
            std::string::npos)
      << v.out;
}
