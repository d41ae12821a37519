// End-to-end through the rar-eval binary on the real data: the dataset statistics of the
// foundation issue and the exact floor scores, plus exit codes for bad input.
//
// What rar-eval prints on the real data is checked two ways: against figures this file
// computes itself from main_data.json and the parts dir with plain code (no rar library:
// a count, a mean, the metric formulas of docs/METRICS.md), which is what the data implies;
// and against the literal figures of ../shared/ikea-manual/README.md and docs/METRICS.md,
// which are regression snapshots: they pin that the documents stay true of this copy of
// the data, and fail when the data or the documented figures drift apart.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <utility>

#include "support.hpp"

using rar::test::rar_eval;

namespace {
std::string data_flag(const std::filesystem::path& d) { return "--data '" + d.string() + "' "; }

nlohmann::json read_main_data(const std::filesystem::path& dir) {
  std::ifstream in(dir / "main_data.json");
  return nlohmann::json::parse(in);
}

std::string fixed(double v, int digits) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// The dataset's figures counted straight from the files.
struct Counted {
  int items = 0, parts = 0, connections = 0, chairs = 0, missing_meshes = 0,
      items_missing_a_mesh = 0;
  std::map<std::string, int> buckets;  // 1-5, 6-10, 11-15, 16+
};

Counted count_dataset(const std::filesystem::path& dir) {
  Counted c;
  for (const auto& it : read_main_data(dir)) {
    const int n = it["parts_ct"];
    ++c.items;
    c.parts += n;
    c.connections += static_cast<int>(it["connection_relation"].size());
    c.chairs += it["category"] == "Chair";
    ++c.buckets[n <= 5 ? "1-5" : n <= 10 ? "6-10" : n <= 15 ? "11-15" : "16+"];
    int missing = 0;
    for (int i = 0; i < n; ++i) {
      char file[16];
      std::snprintf(file, sizeof file, "%02d.obj", i);
      missing += !std::filesystem::is_regular_file(
          dir / "parts" / it["category"].get<std::string>() / it["name"].get<std::string>() / file);
    }
    c.missing_meshes += missing;
    c.items_missing_a_mesh += missing > 0;
  }
  return c;
}

// A floor's macro scores by the formulas of docs/METRICS.md, from main_data.json alone.
struct FloorScore {
  double f1 = 0, p = 0, r = 0, exact = 0, mcc = 0;
  long tp = 0, fp = 0, fn = 0;
};

FloorScore score_floor(const nlohmann::json& items, const std::string& floor) {
  FloorScore s;
  for (const auto& it : items) {
    const int n = it["parts_ct"];
    std::set<std::pair<int, int>> truth, pred;
    for (const auto& c : it["connection_relation"])
      truth.insert(std::minmax(c[0].get<int>(), c[1].get<int>()));
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j)
        if (floor == "complete" || (floor == "chain" && j == i + 1) || (floor == "star" && i == 0))
          pred.insert({i, j});
    long tp = 0;
    for (const auto& e : pred) tp += truth.count(e);
    const long fp = static_cast<long>(pred.size()) - tp, fn = static_cast<long>(truth.size()) - tp;
    const long tn = static_cast<long>(n) * (n - 1) / 2 - tp - fp - fn;
    const double p = pred.empty() ? 0 : double(tp) / pred.size();
    const double r = truth.empty() ? 0 : double(tp) / truth.size();
    const double den = double(tp + fp) * (tp + fn) * (tn + fp) * (tn + fn);
    s.p += p;
    s.r += r;
    s.f1 += p + r > 0 ? 2 * p * r / (p + r) : 0;
    s.exact += pred == truth;
    s.mcc += den > 0 ? (double(tp) * tn - double(fp) * fn) / std::sqrt(den) : 0;
    s.tp += tp;
    s.fp += fp;
    s.fn += fn;
  }
  const double k = static_cast<double>(items.size());
  s.f1 /= k;
  s.p /= k;
  s.r /= k;
  s.exact /= k;
  s.mcc /= k;
  return s;
}
}  // namespace

TEST(Cli, DatasetStatsOnRealData) {
  RAR_REQUIRE_REAL_DATA(dir);
  auto r = rar_eval(data_flag(dir) + "dataset stats");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  // What the files imply, counted here.
  const Counted c = count_dataset(dir);
  for (const std::string& row :
       {"| Items | " + std::to_string(c.items) + " |",
        "| Parts | " + std::to_string(c.parts) + " | " + fixed(double(c.parts) / c.items, 2) + " |",
        "| Connections | " + std::to_string(c.connections) + " | " +
            fixed(double(c.connections) / c.items, 2) + " |",
        "| Chair | " + std::to_string(c.chairs) + " |",
        "| Part meshes missing | " + std::to_string(c.missing_meshes) + " |",
        "| Items with a missing mesh | " + std::to_string(c.items_missing_a_mesh) + " |"})
    EXPECT_NE(r.out.find(row), std::string::npos) << row << "\n" << r.out;
  for (const auto& [bucket, count] : c.buckets)
    EXPECT_NE(r.out.find("| " + bucket + " | " + std::to_string(count) + " |"), std::string::npos)
        << bucket;
  // Regression snapshot: the figures ../shared/ikea-manual/README.md states for this copy.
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
  const nlohmann::json truth = read_main_data(dir);
  struct Expect {
    const char* name;
    double f1, p, r, exact, mcc;
    long tp, fp, fn;
  };
  // Regression snapshot: the floor figures docs/METRICS.md prints for the 102 items, so
  // that the document stays true; the same figures are derived from the data below.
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
    // What the data implies: the floor's pairs scored by the formulas of docs/METRICS.md.
    const FloorScore d = score_floor(truth, e.name);
    EXPECT_EQ(o["items"], truth.size());
    EXPECT_NEAR(o["f1"].get<double>(), d.f1, 1e-9);
    EXPECT_NEAR(o["precision"].get<double>(), d.p, 1e-9);
    EXPECT_NEAR(o["recall"].get<double>(), d.r, 1e-9);
    EXPECT_NEAR(o["exact"].get<double>(), d.exact, 1e-12);
    EXPECT_NEAR(o["mcc"].get<double>(), d.mcc, 1e-9);
    EXPECT_EQ(o["tp"], d.tp);
    EXPECT_EQ(o["fp"], d.fp);
    EXPECT_EQ(o["fn"], d.fn);
  }
}

TEST(Cli, ScoresAPredictionsFileAndIsDeterministic) {
  RAR_REQUIRE_REAL_DATA(dir);
  rar::test::TempDir tmp;
  auto p = tmp.path() / "mine.jsonl";
  // Bench/applaro truth: (0,2) (0,3) (1,2) (1,3); predict two right, one wrong, one invalid.
  // The invalid pair is dropped, so P = 2/3, R = 2/4, F1 = 2PR/(P+R) = 4/7 = 0.571.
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
  const int missing = count_dataset(dir).missing_meshes;  // mesh files absent, counted here
  EXPECT_NE(r.out.find("0 unreadable, " + std::to_string(missing) + " missing"), std::string::npos)
      << r.out;
  // Regression snapshot: the 22 of ../shared/ikea-manual/MISSING_PARTS.txt.
  EXPECT_NE(r.out.find("0 unreadable, 22 missing"), std::string::npos) << r.out;
  EXPECT_EQ(rar_eval(data_flag(dir) + "dataset validate --strict").exit_code, 3);
}
