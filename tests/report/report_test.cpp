// Reports from small inline runs: the tolerant results reader, rescoring, failed items,
// the paper-beside tables, plots and the regression gate.
#include "rar/report.hpp"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <fstream>

#include "rar/image.hpp"
#include "rar/util.hpp"
#include "support.hpp"

using namespace rar;
using rar::test::TempDir;

namespace {

const char* kData = R"([
  {"category": "Chair", "name": "a", "parts_ct": 4, "assembly_tree": [0, 1, 2, 3],
   "connection_relation": [[0, 1], [1, 2], [2, 3]]},
  {"category": "Chair", "name": "b", "parts_ct": 3, "assembly_tree": [0, 1, 2],
   "connection_relation": [[0, 1], [0, 2]]},
  {"category": "Table", "name": "c", "parts_ct": 5, "assembly_tree": [0, 1, 2, 3, 4],
   "connection_relation": [[0, 1], [0, 2], [0, 3], [0, 4]]},
  {"category": "Table", "name": "d", "parts_ct": 7, "assembly_tree": [0, 1, 2, 3, 4, 5, 6],
   "connection_relation": [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6]]},
  {"category": "Bench", "name": "e", "parts_ct": 12,
   "assembly_tree": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
   "connection_relation": [[0, 1], [0, 2], [0, 3], [0, 4], [0, 5], [0, 6], [0, 7], [0, 8],
                           [0, 9], [0, 10], [0, 11]]}
])";

Dataset dataset() { return Dataset::parse(kData, "main_data.json"); }

void write(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

nlohmann::json paper() {
  return nlohmann::json::parse(
      read_file(std::filesystem::path(RAR_SOURCE_DIR) / "data/paper_results.json"));
}

const Table* find_table(const Report& r, const std::string& id) {
  for (const auto& t : r.tables)
    if (t.id == id) return &t;
  return nullptr;
}

// The cell of `table` in the row whose first column is `row`, under `column`.
std::string cell(const Table& t, const std::string& row, const std::string& column) {
  auto col = std::find(t.columns.begin(), t.columns.end(), column);
  if (col == t.columns.end()) return "<no column " + column + ">";
  for (const auto& r : t.rows)
    if (!r.empty() && r[0].text == row) return r[col - t.columns.begin()].text;
  return "<no row " + row + ">";
}

// A run whose every item gets the true edges except those listed, which get none.
rar::Run truth_run(const std::string& config, const Dataset& ds,
                   const std::vector<std::string>& wrong = {}) {
  rar::Run run{config, config};
  for (const auto& it : ds.items()) {
    bool w = std::find(wrong.begin(), wrong.end(), it.id()) != wrong.end();
    run.predictions[it.id()] = Prediction{it.id(), w ? EdgeSet{} : it.connections};
  }
  return run;
}

std::vector<const Item*> all_items(const Dataset& ds) { return ds.select("all"); }

}  // namespace

// A run's results are read by the one results reader: grouped by config, the line that
// counts per (config, item), entries validated by the one scoring rule.
TEST(ReadRuns, GroupsRunnerLinesByConfig) {
  Dataset ds = dataset();
  TempDir dir;
  write(dir.path() / "run1/results.jsonl",
        R"({"type": "run", "version": 1}
{"type": "item", "config": "zero-shot", "method": "zero-shot", "item": "Chair/a", "status": "ok", "edges": [[0, 1], [1, 2], [2, 3]], "metrics": {"f1": 0.0}}
{"type": "item", "config": "zero-shot", "method": "zero-shot", "item": "Chair/b", "status": "api_error", "edges": []}
{"type": "item", "config": "rag-images/k=3/within", "method": "rag-images", "k": 3, "retrieval": "within", "item": "Chair/a", "status": "ok", "edges": [[0, 1]]}
{"type": "item", "config": "rag-images/k=1/within", "method": "rag-images", "k": 1, "retrieval": "within", "item": "Chair/a", "status": "ok", "edges": [[1, 0], [0, 1], [5, 6]]}

{"type": "item", "config": "zero-shot", "method": "zero-shot", "item": "Chair/b", "status": "ok", "edges": [[0, 1]]}
{"type": "item", "config": "zero-shot", "method": "zero-shot", "item": "Nope/x", "status": "ok", "edges": []}
{"type": "item", "config": "zero-shot", "method": "zero-shot", "item": "Table/c", "status": "parse_error", "reason": "no JSON"}
{"type": "item", "config": "my label", "item": "Table/d", "status": "ok", "edges": []}
{"type": "item", "config": "zero-sh)");
  auto runs = read_runs(dir.path() / "run1", ds);
  ASSERT_EQ(runs.size(), 4u);
  EXPECT_EQ(runs[0].config, "zero-shot");
  EXPECT_EQ(runs[1].config, "rag-images/k=3/within");
  EXPECT_EQ(runs[2].config, "rag-images/k=1/within");
  EXPECT_EQ(runs[3].config, "my label");
  EXPECT_EQ(runs[3].method, "my label");  // no method: the config
  EXPECT_EQ(runs[1].method, "rag-images");
  EXPECT_EQ(runs[1].k, 3);
  EXPECT_EQ(runs[1].retrieval, "within");
  EXPECT_EQ(runs[2].k, 1);

  const rar::Run& zs = runs[0];
  // The later ok line for Chair/b replaces its failure (a resumed run).
  EXPECT_EQ(zs.failed_items, std::vector<std::string>{"Table/c"});
  EXPECT_EQ(zs.unknown_items, std::vector<std::string>{"Nope/x"});
  EXPECT_EQ(zs.predictions.at("Chair/b").edges, (EdgeSet{{0, 1}}));
  EXPECT_TRUE(zs.predictions.at("Table/c").edges.empty());
  EXPECT_EQ(runs[1].predictions.at("Chair/a").edges, (EdgeSet{{0, 1}}));
  const Prediction& k1 = runs[2].predictions.at("Chair/a");
  EXPECT_EQ(k1.edges, (EdgeSet{{0, 1}}));
  EXPECT_EQ(k1.duplicates, 1);
  EXPECT_EQ(k1.out_of_range, 1);
}

// A plain predictions file has one set of field names (docs/FORMATS.md, "Predictions"):
// item, connections as [i, j] or {part1, part2}, and an optional config label. A line in
// another layout is an error naming the file, line and field, not a guess.
TEST(ReadRuns, PlainPredictionsHaveOneSetOfFieldNames) {
  Dataset ds = dataset();
  TempDir dir;
  write(dir.path() / "mine.jsonl",
        R"({"item": "Chair/a", "connections": [{"part1": 0, "part2": 1}]}
{"item": "Chair/a", "config": "other", "connections": [[1, 2], [2, 1]]}
)");
  auto runs = read_runs(dir.path() / "mine.jsonl", ds);
  ASSERT_EQ(runs.size(), 2u);
  EXPECT_EQ(runs[0].config, "mine");
  EXPECT_EQ(runs[0].predictions.at("Chair/a").edges, (EdgeSet{{0, 1}}));
  EXPECT_EQ(runs[1].config, "other");
  EXPECT_EQ(runs[1].predictions.at("Chair/a").duplicates, 1);
  write(dir.path() / "layout.jsonl",
        R"({"method": "zero-shot", "item": "Chair/a", "status": "ok", "predicted": [[0, 1]]}
)");
  try {
    read_runs(dir.path() / "layout.jsonl", ds);
    ADD_FAILURE() << "a line without connections was read";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("layout.jsonl:1 (Chair/a): field 'connections'"),
              std::string::npos)
        << e.what();
  }
}

// A truncated line (an answer cut at the token limit) is scored on the complete entries it
// held, as the runner's tables score it, and still counts as failed: it is not final.
TEST(ReadRuns, TruncatedLinesAreScoredOnTheirEdgesAndCountAsFailed) {
  Dataset ds = dataset();
  TempDir dir;
  write(
      dir.path() / "run" / "results.jsonl",
      R"({"type": "item", "config": "zero-shot", "item": "Chair/a", "status": "truncated", "edges": [[0, 1]]}
{"type": "item", "config": "zero-shot", "item": "Chair/b", "status": "api_error", "edges": []}
)");
  auto runs = read_runs(dir.path() / "run", ds);
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0].predictions.at("Chair/a").edges, (EdgeSet{{0, 1}}));
  EXPECT_EQ(runs[0].failed_items, (std::vector<std::string>{"Chair/a", "Chair/b"}));
}

TEST(ReadRuns, PlainPredictionsAreARunNamedAfterTheFile) {
  Dataset ds = dataset();
  TempDir dir;
  write(dir.path() / "mine.jsonl", "{\"item\": \"Chair/a\", \"connections\": [[0, 1]]}\n");
  auto runs = read_runs(dir.path() / "mine.jsonl", ds);
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0].config, "mine");
  EXPECT_EQ(runs[0].predictions.at("Chair/a").edges, (EdgeSet{{0, 1}}));
}

TEST(ReadRuns, BadInputNamesFileLineAndField) {
  Dataset ds = dataset();
  TempDir dir;
  auto expect_error = [&](const std::string& text, std::vector<std::string> fragments) {
    write(dir.path() / "bad.jsonl", text);
    try {
      read_runs(dir.path() / "bad.jsonl", ds);
      ADD_FAILURE() << "no error for: " << text;
    } catch (const DataError& e) {
      for (const auto& f : fragments)
        EXPECT_NE(std::string(e.what()).find(f), std::string::npos) << e.what() << " lacks " << f;
    }
  };
  expect_error(
      "{\"item\": \"Chair/a\", \"connections\": []}\n{oops\n{\"item\": \"Chair/b\", "
      "\"connections\": []}\n",
      {"bad.jsonl:2", "malformed JSON"});
  expect_error("{\"method\": \"m\", \"item\": \"Chair/a\", \"status\": \"ok\"}\n",
               {"bad.jsonl:1", "Chair/a", "'connections'"});
  const std::string item = R"({"type": "item", "config": "m", "item": "Chair/a", )";
  expect_error(item + R"("status": "ok"})" + "\n", {"bad.jsonl:1", "Chair/a", "'edges'"});
  expect_error(item + R"("status": "ok", "edges": [[0, "x"]]})" + "\n",
               {"Chair/a", "'edges'", "integer"});
  expect_error(item + R"("status": "ok", "k": "3", "edges": []})" + "\n", {"'k'"});
  expect_error("{\"method\": \"m\", \"connections\": []}\n", {"bad.jsonl:1", "'item'"});
  EXPECT_THROW(read_runs(dir.path() / "nothing-here", ds), DataError);
  std::filesystem::create_directories(dir.path() / "empty-dir");
  EXPECT_THROW(read_runs(dir.path() / "empty-dir", ds), DataError);
}

TEST(ReadRuns, ConfigsOfALaterRunAreLabelledByItsRun) {
  Dataset ds = dataset();
  TempDir dir;
  const std::string zs =
      R"({"type": "item", "config": "zero-shot", "item": "Chair/a", "status": "ok", "edges": [[0, 1]]})"
      "\n";
  write(
      dir.path() / "runA/results.jsonl",
      zs +
          R"({"type": "item", "config": "chain", "item": "Chair/a", "status": "ok", "edges": []})" +
          "\n");
  write(dir.path() / "runB/results.jsonl", zs);
  write(dir.path() / "other/runB/results.jsonl", zs);  // a second run named runB
  write(dir.path() / "mine.jsonl", "{\"item\": \"Chair/a\", \"connections\": [[0, 1]]}\n");
  const std::vector<std::filesystem::path> paths{
      dir.path() / "runA", dir.path() / "runB", dir.path() / "other/runB",
      dir.path() / "mine.jsonl", dir.path() / "other/runB"};
  auto runs = read_all_runs(paths, ds);
  std::vector<std::string> labels, sources;
  for (const auto& r : runs) {
    labels.push_back(r.config);
    sources.push_back(r.source);
  }
  EXPECT_EQ(labels, (std::vector<std::string>{
                        "zero-shot", "chain", "zero-shot [runB]",
                        "zero-shot [" + (dir.path() / "other/runB").string() + "]",
                        "mine",  // a predictions file's label already is its run
                        "zero-shot [" + (dir.path() / "other/runB").string() + "] #5"}));
  EXPECT_EQ(sources, (std::vector<std::string>{"runA", "runA", "runB", "runB", "mine", "runB"}));
  EXPECT_EQ(runs[2].method, "zero-shot");  // the label changes, the method does not
}

TEST(BuildReport, EachRunIsScoredOnItsOwnItemsAndPairsOnTheCommonOnes) {
  Dataset ds = dataset();
  auto only = [&](const std::string& config, const std::vector<std::string>& ids) {
    rar::Run run{config, config};
    for (const auto& id : ids) run.predictions[id] = Prediction{id, ds.find(id)->connections};
    return run;
  };
  // A is perfect on its 2 items, C on its 1; they share none.
  std::vector<rar::Run> runs{only("A", {"Chair/a", "Chair/b"}), only("C", {"Table/d"})};
  ReportOptions o;
  o.bootstrap.resamples = 100;
  Report r = build_report(runs, 0, all_items(ds), o);
  EXPECT_EQ(r.item_set, ItemSet::kOwn);
  EXPECT_EQ(r.methods[0].board.overall.items, 2);
  EXPECT_DOUBLE_EQ(r.methods[0].overall.at(Metric::kF1).estimate, 1.0);  // not 2/5
  EXPECT_EQ(r.methods[1].board.overall.items, 1);
  ASSERT_EQ(r.paired.size(), 3u);
  for (const auto& p : r.paired) {
    EXPECT_EQ(p.items, 0);
    EXPECT_FALSE(p.tested());
  }
  const Table* paired = find_table(r, "paired_tests");
  ASSERT_TRUE(paired);
  EXPECT_EQ(cell(*paired, "A", "Items"), "0");
  EXPECT_EQ(cell(*paired, "A", "p (two-sided)"), "-");
  EXPECT_TRUE(report_json(r)["paired"][0]["p_value"].is_null());
  // Count is the report's items in a group; a method scored on fewer says how many.
  const Table* parts = find_table(r, "by_parts");
  ASSERT_TRUE(parts);
  EXPECT_EQ(cell(*parts, "1-5", "Count"), "3");
  EXPECT_EQ(cell(*parts, "1-5", "A F1").substr(0, 5), "1.000");
  EXPECT_NE(cell(*parts, "1-5", "A F1").find("(n=2)"), std::string::npos);
  EXPECT_EQ(cell(*parts, "1-5", "C F1"), "-");

  o.item_set = ItemSet::kIntersection;
  EXPECT_THROW(build_report(runs, 0, all_items(ds), o), DataError);
  o.item_set = ItemSet::kUnion;
  Report u = build_report(runs, 0, all_items(ds), o);
  EXPECT_EQ(u.methods[0].board.overall.items, 5);
  EXPECT_DOUBLE_EQ(u.methods[0].overall.at(Metric::kF1).estimate, 0.4);
  EXPECT_EQ(u.methods[0].missing_items.size(), 3u);
  EXPECT_EQ(cell(*find_table(u, "main_results"), "A", "Missing"), "3");
  EXPECT_EQ(u.paired[0].items, 0);  // missing items are never paired

  EXPECT_EQ(parse_item_set("union"), ItemSet::kUnion);
  EXPECT_EQ(item_set_name(ItemSet::kIntersection), "intersection");
  EXPECT_THROW(parse_item_set("all"), std::invalid_argument);
}

TEST(BuildReport, RescoresEdgesAndScoresFailuresAsEmpty) {
  Dataset ds = dataset();
  TempDir dir;
  // Stored metrics claim perfection; the edges are wrong; the report must not trust them.
  write(
      dir.path() / "results.jsonl",
      R"({"type": "item", "config": "zero-shot", "item": "Chair/a", "status": "ok", "edges": [[0, 3]], "metrics": {"f1": 1.0}}
{"type": "item", "config": "zero-shot", "item": "Chair/b", "status": "api_error", "edges": [[0, 1], [0, 2]], "metrics": {"f1": 1.0}}
)");
  auto runs = read_runs(dir.path(), ds);
  ReportOptions o;
  o.bootstrap.resamples = 500;
  o.paper = paper();
  Report r = build_report(runs, 0, {ds.find("Chair/a"), ds.find("Chair/b")}, o);
  ASSERT_EQ(r.methods.size(), 1u);
  const MethodReport& m = r.methods[0];
  EXPECT_DOUBLE_EQ(m.overall.at(Metric::kF1).estimate, 0.0);
  EXPECT_EQ(m.failed_items, std::vector<std::string>{"Chair/b"});
  EXPECT_EQ(m.paper_key, "zero-shot");
  const Table* main = find_table(r, "main_results");
  ASSERT_TRUE(main);
  EXPECT_EQ(cell(*main, "zero-shot", "Paper F1"), "0.446");
  EXPECT_EQ(cell(*main, "zero-shot", "Failed"), "1");
  ASSERT_TRUE(find_table(r, "failed_items"));
}

TEST(BuildReport, PaperBesideOursFloorsAndAblationTables) {
  Dataset ds = dataset();
  std::vector<rar::Run> runs;
  for (int k : {1, 3, 5}) {
    rar::Run run =
        truth_run(fmt::format("rag k={}", k), ds,
                  k == 1 ? std::vector<std::string>{"Chair/a"} : std::vector<std::string>{});
    run.method = "rag-images";
    run.k = k;
    run.retrieval = "within";
    runs.push_back(run);
  }
  rar::Run cross = truth_run("rag k=3 cross", ds, {"Chair/a", "Chair/b"});
  cross.method = "rag-images";
  cross.k = 3;
  cross.retrieval = "cross";
  runs.push_back(cross);
  runs.push_back(predictor_run("complete", ds, all_items(ds)));
  ReportOptions o;
  o.bootstrap.resamples = 500;
  o.paper = paper();
  Report r = build_report(runs, 1, all_items(ds), o);
  ASSERT_EQ(r.methods.size(), 5u);
  EXPECT_TRUE(r.methods.back().floor);
  EXPECT_FALSE(r.methods.front().floor);
  // Only the k = 3 within run matches the paper's rag-images main-results configuration.
  EXPECT_EQ(r.methods[0].paper_key, "");
  EXPECT_EQ(r.methods[1].paper_key, "rag-images");
  EXPECT_EQ(r.methods[3].paper_key, "");

  const Table* main = find_table(r, "main_results");
  ASSERT_TRUE(main);
  EXPECT_EQ(cell(*main, "rag k=3", "Paper F1"), "0.513");
  EXPECT_EQ(cell(*main, "rag k=3", "F1 [95% CI]").substr(0, 5), "1.000");
  EXPECT_EQ(cell(*main, "complete", "Paper F1"), "-");

  const Table* k = find_table(r, "k_ablation");
  ASSERT_TRUE(k);
  EXPECT_EQ(cell(*k, "rag k=1", "Paper F1"), "0.475");
  EXPECT_EQ(cell(*k, "rag k=5", "Paper Exact"), "6.9%");
  EXPECT_EQ(cell(*k, "rag k=3 cross", "Paper F1"), "-");  // the paper's ablation is within

  const Table* s = find_table(r, "retrieval_strategy");
  ASSERT_TRUE(s);
  EXPECT_EQ(cell(*s, "rag k=3 cross", "Paper F1"), "0.441");
  // cross - within: two of five items lost their F1 of 1.
  std::string diff = cell(*s, "", "F1 [95% CI]");
  EXPECT_EQ(diff.substr(0, 6), "-0.400") << diff;

  const Table* parts = find_table(r, "by_parts");
  ASSERT_TRUE(parts);
  EXPECT_EQ(cell(*parts, "1-5", "Paper F1 (full-manual)"), "0.736");
  EXPECT_EQ(cell(*parts, "1-5", "Count"), "3");
  const Table* err = find_table(r, "error_analysis");
  ASSERT_TRUE(err);
  EXPECT_EQ(cell(*err, "Paper (full-manual)", "Correct (TP)"), "420");
  ASSERT_TRUE(find_table(r, "paired_tests"));

  // Every number is in the JSON, with its format version.
  nlohmann::json j = report_json(r);
  EXPECT_EQ(j["format_version"], kReportFormatVersion);
  EXPECT_EQ(j["methods"].size(), 5u);
  EXPECT_TRUE(j["methods"][0]["intervals"].contains("mcc"));
  EXPECT_FALSE(j["paired"].empty());
  EXPECT_NE(report_numbers_csv(r).find("main_results,complete,f1,"), std::string::npos);
}

TEST(Plots, WrittenDeterministicallyAsPng) {
  Dataset ds = dataset();
  std::vector<rar::Run> runs;
  for (int k : {1, 3}) {
    rar::Run run = truth_run(fmt::format("rag k={}", k), ds, {"Table/d"});
    run.method = "rag-images";
    run.k = k;
    run.retrieval = "within";
    runs.push_back(run);
  }
  runs.push_back(predictor_run("star", ds, all_items(ds)));
  ReportOptions o;
  o.bootstrap.resamples = 200;
  o.paper = paper();
  Report r = build_report(runs, 1, all_items(ds), o);
  TempDir a, b;
  auto files = write_plots(r, a.path());
  write_plots(r, b.path());
  ASSERT_EQ(files.size(), 4u);  // k varies: the k-ablation plot is drawn too
  for (const auto& [file, caption] : files) {
    std::string bytes = read_file(a.path() / file);
    ASSERT_GT(bytes.size(), 1000u) << file;
    EXPECT_EQ(bytes.substr(1, 3), "PNG") << file;
    EXPECT_EQ(bytes, read_file(b.path() / file)) << file << " differs between two writes";
    EXPECT_FALSE(caption.empty());
  }
  // Without varying k there is no k plot.
  Report flat = build_report({runs[0], runs[2]}, 1, all_items(ds), o);
  EXPECT_EQ(write_plots(flat, a.path()).size(), 3u);
}

// One pair's figures in report.json, known: A right on every item, B wrong (empty) on Chair/b
// and Table/d, so the per-item F1 differences in item order are d = (0, 1, 0, 1, 0).
// - estimate 2/5 = 0.4;
// - interval: a resample's mean is (ones drawn) / 5; it is 0 with probability 0.6^5 = 7.8 %,
//   above 2.5 %, so low = 0; at least 0.8 with 5 * 0.4^4 * 0.6 + 0.4^5 = 8.7 % and exactly 1
//   with 1.0 %, so high = 0.8;
// - p: a flip keeps |sum| = 2 when both ones keep or both lose their sign, 2 of 4 patterns,
//   so the exact p is 0.5; 10,000 seeded flips count 4,995 extreme
//   (`tests/report/bootstrap_reference.py '{"case": "paired", "a": [1, 1, 1, 1, 1],
//   "b": [1, 0, 1, 0, 1], "resamples": 10000, "seed": 1}'`): p = 4996 / 10001.
TEST(BuildReport, PairedTestOfAKnownPairInReportJson) {
  Dataset ds = dataset();
  std::vector<rar::Run> runs{truth_run("A", ds), truth_run("B", ds, {"Chair/b", "Table/d"})};
  ReportOptions o;  // the defaults: 10,000 resamples, seed 1, level 0.95
  Report r = build_report(runs, 0, all_items(ds), o);
  const nlohmann::json j = report_json(r);
  EXPECT_EQ(j["bootstrap"]["resamples"], 10000);
  EXPECT_EQ(j["bootstrap"]["seed"], 1);
  const nlohmann::json* f1 = nullptr;
  for (const auto& p : j["paired"])
    if (p["a"] == "A" && p["b"] == "B" && p["metric"] == "f1") f1 = &p;
  ASSERT_TRUE(f1) << j["paired"].dump();
  EXPECT_EQ((*f1)["items"], 5);
  EXPECT_DOUBLE_EQ((*f1)["mean_a"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ((*f1)["mean_b"].get<double>(), 0.6);
  EXPECT_DOUBLE_EQ((*f1)["difference"]["estimate"].get<double>(), 0.4);
  EXPECT_EQ((*f1)["difference"]["low"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ((*f1)["difference"]["high"].get<double>(), 0.8);
  EXPECT_DOUBLE_EQ((*f1)["p_value"].get<double>(), 4996.0 / 10001.0);
  EXPECT_NEAR((*f1)["p_value"].get<double>(), 0.5, 0.01);  // the exact p
  // The same in numbers.csv, to its 6 decimals.
  const std::string csv = report_numbers_csv(r);
  EXPECT_NE(csv.find("paired_tests,A vs B,f1 p_value,0.499550"), std::string::npos) << csv;
}

// What the bar charts show, read back from their pixels. The layout is the one of
// src/report/plots_cairo.cpp: a 960 x 540 canvas whose plot area spans x 75..730 and
// y 460 (F1 0) .. 55 (F1 1), so F1 v is a bar 405 v pixels high; G groups of width 655 / G,
// M bars in 80 % of each. A is right on every item and B wrong on Chair/b and Table/d, so
// by part count (1-5: a, b, c; 6-10: d; 11-15: e) A's bars are 1, 1, 1 and B's 2/3, 0, 1.
TEST(Plots, BarsAreAsHighAsTheirF1AndMarkersWhereTheirPrecisionAndRecallAre) {
  Dataset ds = dataset();
  std::vector<rar::Run> runs{truth_run("A", ds), truth_run("B", ds, {"Chair/b", "Table/d"})};
  ReportOptions o;
  o.bootstrap.resamples = 200;
  Report r = build_report(runs, 0, all_items(ds), o);
  TempDir dir;
  write_plots(r, dir.path());
  const Image bars = to_rgb8(read_image(dir.path() / "f1_by_parts.png"));
  ASSERT_EQ(bars.width, 960);
  ASSERT_EQ(bars.height, 540);
  auto pixel = [](const Image& img, int x, int y) {
    const std::uint8_t* p = img.data.data() + (static_cast<std::size_t>(y) * img.width + x) * 3;
    return std::array<int, 3>{p[0], p[1], p[2]};
  };
  // In a column a quarter into the bar (clear of the whisker at its centre): the colour
  // just above the x axis (row 458; the axis line at 460 blends into row 459) and the
  // height from the axis to the highest row of that colour in one run.
  const double gw = 655.0 / 3, bw = gw * 0.8 / 2;
  auto bar = [&](int group, int method) {
    const int x = static_cast<int>(75 + group * gw + gw * 0.1 + method * bw + 1 + (bw - 2) / 4);
    const auto colour = pixel(bars, x, 458);
    int top = 458;
    while (top > 0 && pixel(bars, x, top - 1) == colour) --top;
    return std::make_pair(460 - top, colour);
  };
  const std::array<int, 3> white{255, 255, 255};
  const double want[2][3] = {{1, 1, 1}, {2.0 / 3, 0, 1}};
  for (int m = 0; m < 2; ++m)
    for (int g = 0; g < 3; ++g) {
      auto [h, colour] = bar(g, m);
      SCOPED_TRACE("method " + std::to_string(m) + ", group " + std::to_string(g));
      if (want[m][g] == 0) {
        EXPECT_EQ(colour, white);  // no bar: the plot area's background
        continue;
      }
      EXPECT_NE(colour, white);
      EXPECT_NEAR(h, 405 * want[m][g], 1.0);
      EXPECT_EQ(colour, bar(0, m).second) << "a method keeps its colour across groups";
    }
  EXPECT_NE(bar(0, 0).second, bar(0, 1).second);

  // Precision against recall: A at (1, 1), B at (3/5, 3/5) (two of five items empty, so
  // both means lose 2/5); each dot (radius 5.5) is drawn in its method's bar colour.
  const Image pr = to_rgb8(read_image(dir.path() / "precision_recall.png"));
  auto at = [&](double recall, double precision) {
    return pixel(pr, static_cast<int>(75 + recall * 655), static_cast<int>(460 - precision * 405));
  };
  EXPECT_DOUBLE_EQ(r.methods[1].overall.at(Metric::kPrecision).estimate, 0.6);
  EXPECT_DOUBLE_EQ(r.methods[1].overall.at(Metric::kRecall).estimate, 0.6);
  EXPECT_EQ(at(0.6, 0.6), bar(0, 1).second);
  EXPECT_EQ(at(1.0, 1.0), bar(0, 0).second);
  EXPECT_EQ(at(0.35, 0.25), white);  // off every grid line, iso-line and marker
}

TEST(Gate, PassesOnItsOwnBaselineAndTripsOnAPlantedDrop) {
  Dataset ds = dataset();
  ReportOptions o;
  o.bootstrap.resamples = 100;
  auto items = all_items(ds);
  Report good = build_report({truth_run("m", ds), predictor_run("chain", ds, items)}, 1, items, o);
  Baseline base = baseline_of(good);
  EXPECT_TRUE(check_baseline(good, base, 0.0).empty());

  // Round trip through the file format.
  TempDir dir;
  write_file_atomic(dir.path() / "base.json", baseline_json(base).dump(2));
  Baseline back = read_baseline(dir.path() / "base.json");
  EXPECT_EQ(back.items, base.items);
  ASSERT_EQ(back.cells.size(), base.cells.size());
  EXPECT_TRUE(check_baseline(good, back, 0.0).empty());

  // One item of five loses everything: macro F1 drops from 1.0 to 0.8.
  Report worse = build_report({truth_run("m", ds, {"Chair/b"}), predictor_run("chain", ds, items)},
                              1, items, o);
  auto failures = check_baseline(worse, back, 0.01);
  ASSERT_FALSE(failures.empty());
  bool named = false;
  for (const auto& f : failures) {
    EXPECT_EQ(f.cell.row, "m");  // the floor did not move
    std::string msg = f.message();
    if (f.cell.table == "main_results" && f.cell.column == "f1") {
      named = true;
      EXPECT_NE(msg.find("'main_results'"), std::string::npos) << msg;
      EXPECT_NE(msg.find("'m'"), std::string::npos) << msg;
      EXPECT_NE(msg.find("0.8000"), std::string::npos) << msg;
      EXPECT_NE(msg.find("1.0000"), std::string::npos) << msg;
      EXPECT_NE(msg.find("0.0100"), std::string::npos) << msg;
    }
  }
  EXPECT_TRUE(named);
  // A drop within the allowance passes.
  EXPECT_TRUE(check_baseline(worse, back, 0.5).empty());
  // A better figure never trips the gate.
  EXPECT_TRUE(check_baseline(good, baseline_of(worse), 0.0).empty());
}

// The floors and offline predictors are deterministic: a figure above their baseline is an
// inflating change to the scorer or a predictor, and fails like a drop; a model's run may
// improve freely. Here the baseline is lowered by 0.05 (as if it had been written before a
// bug inflated the figures) under an allowance of 0.01.
TEST(Gate, DeterministicPredictorsFailWhenTheyRiseToo) {
  Dataset ds = dataset();
  ReportOptions o;
  o.bootstrap.resamples = 100;
  auto items = all_items(ds);
  // "m" a model's run; "star" an offline predictor in a run (not a floor); "chain" a floor.
  Report r = build_report({truth_run("m", ds, {"Chair/b"}), predictor_run("star", ds, items),
                           predictor_run("chain", ds, items)},
                          1, items, o);
  Baseline lowered = baseline_of(r);
  for (auto& c : lowered.cells) c.value -= 0.05;
  std::map<std::string, int> failed_rows;
  for (const auto& f : check_baseline(r, lowered, 0.01)) {
    ++failed_rows[f.cell.row];
    EXPECT_FALSE(f.missing);
    const std::string msg = f.message();
    EXPECT_NE(msg.find("above the baseline"), std::string::npos) << msg;
    EXPECT_NE(msg.find("deterministic predictor"), std::string::npos) << msg;
    EXPECT_NE(msg.find("0.0500"), std::string::npos) << msg;
    EXPECT_NE(msg.find("--write-baseline"), std::string::npos) << msg;
  }
  EXPECT_EQ(failed_rows.count("m"), 0u) << "a model's run may improve";
  std::size_t star_cells = 0, chain_cells = 0;
  for (const auto& c : lowered.cells) {
    star_cells += c.row == "star";
    chain_cells += c.row == "chain";
  }
  // Every cell above 0.05 rose by 0.05; a cell at 0 (F1 of a group the floor misses) can
  // only have been lowered below 0 and rose too.
  EXPECT_EQ(failed_rows["star"], static_cast<int>(star_cells));
  EXPECT_EQ(failed_rows["chain"], static_cast<int>(chain_cells));
  // Within the allowance either way: passes.
  EXPECT_TRUE(check_baseline(r, lowered, 0.06).empty());
  Baseline raised = baseline_of(r);
  for (auto& c : raised.cells) c.value += 0.005;
  EXPECT_TRUE(check_baseline(r, raised, 0.01).empty());
}

TEST(Gate, CellsAndColumnsFollowTheMetricTable) {
  Dataset ds = dataset();
  ReportOptions o;
  o.bootstrap.resamples = 100;
  auto items = all_items(ds);
  Report r = build_report({truth_run("m", ds)}, 0, items, o);
  std::vector<std::string> gated, columns;
  for (const auto& c : baseline_of(r).cells)
    if (c.table == "main_results") gated.push_back(c.column);
  for (const auto& c : r.tables.front().columns) columns.push_back(c);
  std::vector<std::string> keys, want_columns{"Method", "Items"};
  for (const MetricSpec& m : metric_table()) {
    keys.push_back(m.key);
    want_columns.push_back(std::string(m.label) + " [95% CI]");
  }
  want_columns.push_back("Failed");
  std::sort(keys.begin(), keys.end());  // baseline cells are sorted
  EXPECT_EQ(gated, keys);
  EXPECT_EQ(columns, want_columns);  // no paper given: no Paper columns
  // A metric whose lower is better fails on a rise, and says so.
  GateFailure f{{"main_results", "m", "errors", 0.10}, false, 0.20, 0.01, false};
  EXPECT_NE(f.message().find("0.1000 above the baseline 0.1000"), std::string::npos) << f.message();
}

TEST(Gate, MissingMethodAndOtherItemsFail) {
  Dataset ds = dataset();
  ReportOptions o;
  o.bootstrap.resamples = 100;
  auto items = all_items(ds);
  Report both = build_report({truth_run("m", ds), truth_run("n", ds)}, 0, items, o);
  Report one = build_report({truth_run("m", ds)}, 0, items, o);
  auto failures = check_baseline(one, baseline_of(both), 0.01);
  ASSERT_FALSE(failures.empty());
  for (const auto& f : failures) {
    EXPECT_TRUE(f.missing);
    EXPECT_NE(f.message().find("missing"), std::string::npos);
  }
  std::vector<const Item*> fewer(items.begin(), items.begin() + 2);
  Report small = build_report({truth_run("m", ds)}, 0, fewer, o);
  bool items_named = false;
  for (const auto& f : check_baseline(small, baseline_of(one), 0.01))
    items_named |= f.message().find("covers 5 items but this report covers 2") != std::string::npos;
  EXPECT_TRUE(items_named);
}

TEST(Gate, MalformedBaselineNamesFileAndField) {
  TempDir dir;
  auto p = dir.path() / "b.json";
  auto expect_error = [&](const std::string& text, const std::string& fragment) {
    write(p, text);
    try {
      read_baseline(p);
      ADD_FAILURE() << "no error for " << text;
    } catch (const DataError& e) {
      EXPECT_NE(std::string(e.what()).find("b.json"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  expect_error("{", "malformed JSON");
  expect_error(R"({"format_version": 1, "cells": []})", "'items'");
  expect_error(R"({"format_version": 1, "items": 3, "cells": [{"table": "t", "row": "r"}]})",
               "cells[0].column");
  expect_error(
      R"({"format_version": 1, "items": 3, "cells": [{"table": "t", "row": "r", "column": "c", "value": "x"}]})",
      "cells[0].value");
  EXPECT_THROW(read_baseline(dir.path() / "absent.json"), DataError);
}
