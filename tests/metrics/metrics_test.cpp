// Scorer values checked by hand on small graphs, the empty-set conventions, the predictions
// reader, the trivial floors and the table renderers.
#include "rar/metrics.hpp"

#include <gtest/gtest.h>

#include <fstream>

#include "captured_log.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/util.hpp"
#include "support.hpp"

using namespace rar;

namespace {

Item make_item(const std::string& cat, const std::string& name, int n, EdgeSet truth) {
  Item it;
  it.category = cat;
  it.name = name;
  it.parts_ct = n;
  it.connections = std::move(truth);
  return it;
}

}  // namespace

TEST(Score, HandComputedPathGraph) {
  // Truth: the path 0-1-2-3; predicted (0,1), (0,2), (1,2). 6 candidate pairs.
  Item it = make_item("Chair", "p", 4, {{0, 1}, {1, 2}, {2, 3}});
  ItemScore s = score_item(it, {{0, 1}, {0, 2}, {1, 2}});
  EXPECT_EQ(s.tp, 2);
  EXPECT_EQ(s.fp, 1);
  EXPECT_EQ(s.fn, 1);
  EXPECT_EQ(s.tn, 2);
  EXPECT_DOUBLE_EQ(s.precision, 2.0 / 3);
  EXPECT_DOUBLE_EQ(s.recall, 2.0 / 3);
  EXPECT_DOUBLE_EQ(s.f1, 2.0 / 3);
  // MCC = (tp*tn - fp*fn) / sqrt((tp+fp)(tp+fn)(tn+fp)(tn+fn)) = (4 - 1) / sqrt(3*3*3*3)
  EXPECT_DOUBLE_EQ(s.mcc, 3.0 / 9.0);
  EXPECT_FALSE(s.exact);
}

TEST(Score, ExactAndEmptyConventions) {
  Item it = make_item("Chair", "t", 3, {{0, 1}, {1, 2}});
  ItemScore exact = score_item(it, {{0, 1}, {1, 2}});
  EXPECT_TRUE(exact.exact);
  EXPECT_DOUBLE_EQ(exact.f1, 1.0);
  EXPECT_DOUBLE_EQ(exact.mcc, 1.0);

  ItemScore empty = score_item(it, {});
  EXPECT_DOUBLE_EQ(empty.precision, 0.0);  // documented: empty prediction has precision 0
  EXPECT_DOUBLE_EQ(empty.recall, 0.0);
  EXPECT_DOUBLE_EQ(empty.f1, 0.0);
  EXPECT_DOUBLE_EQ(empty.mcc, 0.0);
  EXPECT_FALSE(empty.exact);

  // The complete graph has no true negatives: MCC is 0 however high its F1.
  ItemScore all = score_item(it, complete_graph(3));
  EXPECT_DOUBLE_EQ(all.recall, 1.0);
  EXPECT_DOUBLE_EQ(all.precision, 2.0 / 3);
  EXPECT_DOUBLE_EQ(all.f1, 0.8);
  EXPECT_DOUBLE_EQ(all.mcc, 0.0);

  // Completely wrong: 4 parts, truth (0,1); predicted (2,3). tp=0 fp=1 fn=1 tn=4.
  Item four = make_item("Chair", "w", 4, {{0, 1}});
  ItemScore wrong = score_item(four, {{2, 3}});
  EXPECT_DOUBLE_EQ(wrong.f1, 0.0);
  EXPECT_DOUBLE_EQ(wrong.mcc, (0.0 * 4 - 1.0 * 1) / std::sqrt(1.0 * 1 * 5 * 5));
}

TEST(Score, ValidationCountsAndDropsBadPairs) {
  RawPrediction raw{"Chair/t", {{1, 0}, {0, 1}, {2, 2}, {0, 3}, {-1, 1}, {2, 1}}};
  Prediction p = validate_prediction(raw, 3);
  EXPECT_EQ(p.edges, (EdgeSet{{0, 1}, {1, 2}}));
  EXPECT_EQ(p.duplicates, 1);
  EXPECT_EQ(p.self_loops, 1);
  EXPECT_EQ(p.out_of_range, 2);
}

TEST(Score, MacroMicroAndBreakdowns) {
  Item a = make_item("Chair", "a", 3, {{0, 1}, {1, 2}});
  Item b = make_item("Table", "b", 7, {{0, 1}});
  Item c = make_item("Table", "c", 3, {{0, 2}});
  std::map<std::string, Prediction> preds;
  preds["Chair/a"] = Prediction{"Chair/a", {{0, 1}}};                  // P 1, R .5, F1 2/3
  preds["Table/b"] = Prediction{"Table/b", {{0, 1}, {2, 3}, {4, 5}}};  // P 1/3, R 1, F1 .5
  // Table/c is missing: scored as empty.
  Scoreboard sb = score_method("m", {&a, &b, &c}, preds);
  EXPECT_EQ(sb.missing_items, (std::vector<std::string>{"Table/c"}));
  EXPECT_EQ(sb.overall.items, 3);
  EXPECT_DOUBLE_EQ(sb.overall.precision, (1.0 + 1.0 / 3 + 0) / 3);
  EXPECT_DOUBLE_EQ(sb.overall.recall, (0.5 + 1.0 + 0) / 3);
  EXPECT_DOUBLE_EQ(sb.overall.f1, (2.0 / 3 + 0.5 + 0) / 3);
  EXPECT_EQ(sb.overall.tp, 2);
  EXPECT_EQ(sb.overall.fp, 2);
  EXPECT_EQ(sb.overall.fn, 2);
  EXPECT_EQ(sb.by_category.at("Table").items, 2);
  EXPECT_DOUBLE_EQ(sb.by_category.at("Table").f1, 0.25);
  EXPECT_EQ(sb.by_bucket.at("1-5").items, 2);
  EXPECT_EQ(sb.by_bucket.at("6-10").items, 1);
}

TEST(Floors, GraphsAreWhatTheySay) {
  EXPECT_EQ(complete_graph(4).size(), 6u);
  EXPECT_EQ(chain_graph(4), (EdgeSet{{0, 1}, {1, 2}, {2, 3}}));
  EXPECT_EQ(star_graph(4), (EdgeSet{{0, 1}, {0, 2}, {0, 3}}));
  EXPECT_TRUE(chain_graph(1).empty());
  EXPECT_TRUE(is_predictor("chain"));
  EXPECT_FALSE(is_predictor("zero-shot"));
  EXPECT_THROW(make_predictor("nope"), std::invalid_argument);
  Dataset ds;
  Item it = make_item("Chair", "a", 5, {});
  EXPECT_EQ(make_predictor("star")->predict(it, ds), star_graph(5));
}

TEST(Predictions, ReadsBothShapesAndNamesBadLines) {
  test::TempDir tmp;
  auto p = tmp.path() / "p.jsonl";
  std::ofstream(p) << R"({"item": "Chair/a", "connections": [[0, 1], [2, 1]]})"
                      "\n"
                   << "\n"
                   << R"({"item": "Table/b", "connections": [{"part1": 3, "part2": 0}]})"
                      "\n"
                   << R"({"item": "Chair/a", "connections": [[0, 2]]})"
                      "\n";
  auto preds = read_predictions(p);
  ASSERT_EQ(preds.size(), 2u);
  EXPECT_EQ(preds[0].item, "Chair/a");
  EXPECT_EQ(preds[0].pairs, (std::vector<std::pair<long, long>>{{0, 2}}));  // later line wins
  EXPECT_EQ(preds[1].pairs, (std::vector<std::pair<long, long>>{{3, 0}}));

  auto bad = tmp.path() / "bad.jsonl";
  std::ofstream(bad) << R"({"item": "Chair/a", "connections": [[0, 1]]})"
                        "\n"
                     << R"({"item": "Chair/b", "connections": [[0, "x"]]})"
                        "\n";
  try {
    read_predictions(bad);
    FAIL();
  } catch (const DataError& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("bad.jsonl:2"), std::string::npos) << m;
    EXPECT_NE(m.find("Chair/b"), std::string::npos) << m;
  }
  auto noitem = tmp.path() / "noitem.jsonl";
  std::ofstream(noitem) << R"({"connections": []})"
                           "\n";
  EXPECT_THROW(read_predictions(noitem), DataError);
}

TEST(Predictions, TornLastLineIsSkipped) {
  test::TempDir tmp;
  auto p = tmp.path() / "torn.jsonl";
  std::ofstream(p) << R"({"item": "Chair/a", "connections": [[0, 1]]})"
                      "\n"
                   << R"({"item": "Chair/b", "connec)";
  auto preds = read_predictions(p);
  ASSERT_EQ(preds.size(), 1u);
  EXPECT_EQ(preds[0].item, "Chair/a");
  // A malformed line in the middle is an error, not silently skipped.
  std::ofstream(p) << R"({"item": "Chair/b", "connec)"
                      "\n"
                   << R"({"item": "Chair/a", "connections": []})"
                      "\n";
  EXPECT_THROW(read_predictions(p), DataError);
}

TEST(Tables, DeterministicAndShapedLikeThePaper) {
  Item a = make_item("Chair", "a", 3, {{0, 1}, {1, 2}});
  Item b = make_item("Table", "b", 7, {{0, 1}});
  std::vector<const Item*> items{&a, &b};
  std::map<std::string, Prediction> preds;
  preds["Chair/a"] = Prediction{"Chair/a", {{0, 1}}};
  Scoreboard m = score_method("zero-shot", items, preds);
  std::map<std::string, Prediction> full;
  for (const Item* it : items) full[it->id()] = Prediction{it->id(), complete_graph(it->parts_ct)};
  Scoreboard floor = score_method("complete", items, full);
  auto tables = results_tables({m}, {floor});
  std::string md = render_tables(tables, TableFormat::kMarkdown);
  EXPECT_EQ(md, render_tables(results_tables({m}, {floor}), TableFormat::kMarkdown));
  EXPECT_NE(md.find("| zero-shot | 0.333 | 0.500 | 0.250 | 0.0% |"), std::string::npos) << md;
  EXPECT_NE(md.find("### F1 by number of parts"), std::string::npos);
  EXPECT_NE(md.find("### Error analysis"), std::string::npos);
  EXPECT_NE(md.find("### Prediction validation"), std::string::npos);  // Table/b missing
  std::string csv = render_tables(tables, TableFormat::kCsv);
  EXPECT_NE(csv.find("main_results,zero-shot,0.333,"), std::string::npos) << csv;
  auto j = nlohmann::json::parse(render_tables(tables, TableFormat::kJson));
  EXPECT_EQ(j["format_version"], kReportFormatVersion);
  EXPECT_EQ(scoreboards_json({m})["methods"][0]["missing_items"][0], "Table/b");
}

TEST(MetricTable, KeysLabelsAndOrderOfTheTables) {
  std::vector<std::string> keys, labels;
  for (const MetricSpec& m : metric_table()) {
    keys.push_back(m.key);
    labels.push_back(m.label);
    EXPECT_EQ(find_metric(m.key), &m);
  }
  EXPECT_EQ(keys, (std::vector<std::string>{"f1", "precision", "recall", "exact", "mcc"}));
  EXPECT_EQ(labels, (std::vector<std::string>{"F1", "Prec.", "Recall", "Exact", "MCC"}));
  EXPECT_EQ(find_metric("no-such-metric"), nullptr);
  EXPECT_TRUE(find_metric("exact")->percent);
  EXPECT_FALSE(find_metric("f1")->percent);
}

TEST(MetricTable, MacroFiguresAreTheMeansOfTheItemValuesAndMatchTheFields) {
  Item a = make_item("Chair", "a", 4, {{0, 1}, {1, 2}, {2, 3}});
  Item b = make_item("Chair", "b", 3, {{0, 1}, {1, 2}});
  std::vector<ItemScore> scores{score_item(a, {{0, 1}, {0, 2}, {1, 2}}),
                                score_item(b, {{0, 1}, {1, 2}})};
  Aggregate agg = aggregate(scores);
  ASSERT_EQ(agg.macro.size(), metric_table().size());
  for (const MetricSpec& m : metric_table())
    EXPECT_EQ(agg.macro.at(m.key), (m.item_value(scores[0]) + m.item_value(scores[1])) / 2)
        << m.key;
  // The same bits as the named fields, so tables built from either are identical.
  EXPECT_EQ(agg.macro.at("f1"), agg.f1);
  EXPECT_EQ(agg.macro.at("precision"), agg.precision);
  EXPECT_EQ(agg.macro.at("recall"), agg.recall);
  EXPECT_EQ(agg.macro.at("exact"), agg.exact);
  EXPECT_EQ(agg.macro.at("mcc"), agg.mcc);
  EXPECT_EQ(agg.macro.at("exact"), 0.5);
}

TEST(MetricTable, PerItemJsonHasEveryMetricAndExactAsABool) {
  Item it = make_item("Chair", "p", 3, {{0, 1}, {1, 2}});
  nlohmann::json j = item_metrics_json(score_item(it, {{0, 1}, {1, 2}}));
  EXPECT_EQ(j.size(), metric_table().size());
  EXPECT_TRUE(j["exact"].is_boolean());
  EXPECT_EQ(j["exact"], true);
  EXPECT_EQ(j["f1"], 1.0);
  EXPECT_EQ(j["mcc"], 1.0);
}

// The parser's message quotes the bytes it stopped at; on a terminal they are escaped
// (\xff, \x1b), never printed raw, both in the warning of a skipped line and in the error.
TEST(JsonlLines, MessagesAboutAMalformedLineEscapeBytesThatAreNotText) {
  const std::string text =
      "{\"item\": \"A/x\"}\n{\"item\": \"\xff\xfe\"}\n\x1b[31m\n{\"item\": \"A/y\"}\n";
  int read = 0;
  {
    rar::test::CapturedLog log;
    rar::for_each_jsonl_line(text, "f.jsonl", rar::MalformedLines::kSkip,
                             [&](nlohmann::json&, const std::string&) { ++read; });
    const std::string said = log.text();
    EXPECT_NE(said.find("f.jsonl:2"), std::string::npos) << said;
    EXPECT_NE(said.find("\\xff"), std::string::npos) << said;
    EXPECT_EQ(said.find('\xff'), std::string::npos) << said;
    EXPECT_EQ(said.find('\x1b'), std::string::npos) << said;
  }
  EXPECT_EQ(read, 2);
  try {
    rar::for_each_jsonl_line(text, "f.jsonl", rar::MalformedLines::kTornLastOnly,
                             [](nlohmann::json&, const std::string&) {});
    ADD_FAILURE() << "a malformed line was read";
  } catch (const rar::DataError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("f.jsonl:2"), std::string::npos) << what;
    EXPECT_NE(what.find("\\xff"), std::string::npos) << what;
    EXPECT_EQ(what.find('\xff'), std::string::npos) << what;
  }
  // Well-formed UTF-8 stays as it is; controls and broken sequences become \xNN.
  const std::string utf8 = "caf\xc3\xa9 \xe2\x9c\x93 \xf0\x9f\x98\x80";
  EXPECT_EQ(rar::printable(utf8), utf8);
  EXPECT_EQ(rar::printable("a\tb\x7f\xc2\x9b\xed\xa0\x80\xc0\xaf\xe2\x9c"),
            "a\\x09b\\x7f\\xc2\\x9b\\xed\\xa0\\x80\\xc0\\xaf\\xe2\\x9c");
}
