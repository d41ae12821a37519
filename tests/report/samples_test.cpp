// The sample reducers of run --samples (docs/METRICS.md, "Repeated samples"): a majority
// vote and a two-level interval worked by hand, every figure of score_samples and
// bootstrap_two_level equal to an independent implementation of the same definitions
// (tests/report/bootstrap_reference.py), and a report of a sampled run: its mean row, its
// +maj and +best rows, the samples table and paired tests on per-item means.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <random>

#include "rar/report.hpp"
#include "support.hpp"

using namespace rar;
using nlohmann::json;

namespace {

json reference(const json& spec) {
  const std::string script = std::string(RAR_SOURCE_DIR) + "/tests/report/bootstrap_reference.py";
  auto r = rar::test::run_command("python3 '" + script + "' '" + spec.dump() + "'");
  if (r.exit_code != 0) {
    ADD_FAILURE() << "bootstrap_reference.py failed: " << r.out;
    return nullptr;
  }
  return json::parse(r.out);
}

bool have_python() { return rar::test::run_command("python3 -c 'pass'").exit_code == 0; }

Prediction prediction(const std::string& item, EdgeSet edges) {
  Prediction p;
  p.item = item;
  p.edges = std::move(edges);
  return p;
}

}  // namespace

// Three samples of one item: {0-1}, {0-1, 1-2}, {1-2, 2-3}. 0-1 and 1-2 are in two of the
// three (more than half), 2-3 in one: the vote is {0-1, 1-2}. With four samples an edge in
// two is not a majority (2 * 2 > 4 is false); a missing sample votes for nothing.
TEST(MajorityVote, KeepsTheEdgesOfMoreThanHalfTheSamples) {
  const Prediction a = prediction("C/x", {{0, 1}}), b = prediction("C/x", {{0, 1}, {1, 2}}),
                   c = prediction("C/x", {{1, 2}, {2, 3}});
  EXPECT_EQ(majority_vote({&a, &b, &c}).edges, (EdgeSet{{0, 1}, {1, 2}}));
  const Prediction d = prediction("C/x", {{2, 3}});
  EXPECT_EQ(majority_vote({&a, &b, &c, &d}).edges, EdgeSet{});
  EXPECT_EQ(majority_vote({&a, &b, nullptr}).edges, (EdgeSet{{0, 1}}));
  EXPECT_EQ(majority_vote({&a, &b, nullptr}).item, "C/x");
}

// With one sample per item there is no second draw: the interval is bootstrap_mean's, to
// the last bit; and an item's samples that all agree give the one-level interval of the
// item means too.
TEST(TwoLevelBootstrap, OneSamplePerItemIsTheOneLevelBootstrap) {
  std::mt19937_64 gen(7);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> v(37);
  for (double& x : v) x = u(gen);
  std::vector<std::vector<double>> one;
  for (double x : v) one.push_back({x});
  const BootstrapOptions o{2000, 3, 0.95};
  const Interval a = bootstrap_mean(v, o), b = bootstrap_two_level(one, o);
  EXPECT_EQ(a.estimate, b.estimate);
  EXPECT_EQ(a.low, b.low);
  EXPECT_EQ(a.high, b.high);
  // Samples that vary widen the interval: the same item means, each item's samples spread
  // by +-0.3 around it.
  std::vector<std::vector<double>> spread;
  for (double x : v) spread.push_back({x - 0.3, x + 0.3});
  const Interval c = bootstrap_two_level(spread, o);
  EXPECT_NEAR(c.estimate, a.estimate, 1e-12);
  EXPECT_GT(c.high - c.low, a.high - a.low);
}

// Every figure of the reducers on a random fixture (items of 3..9 parts, 1..5 samples each
// case, some samples missing), equal to the independent script's.
TEST(SampleReducers, EqualToAnIndependentImplementationOfTheSameDefinitions) {
  if (!have_python()) {
    if (rar::test::in_ci()) FAIL() << "python3 is needed for bootstrap_reference.py";
    GTEST_SKIP() << "no python3";
  }
  std::mt19937_64 gen(2026);
  for (int samples : {1, 2, 3, 5}) {
    const int n_items = 11;
    json data = json::array();
    std::vector<std::vector<EdgeSet>> predicted(n_items);  // [item][sample]
    std::vector<std::vector<bool>> has(n_items);
    for (int i = 0; i < n_items; ++i) {
      const int parts = 3 + static_cast<int>(gen() % 7);
      json tree = json::array(), conns = json::array();
      for (int p = 0; p < parts; ++p) tree.push_back(p);
      for (int p = 0; p + 1 < parts; ++p) conns.push_back({p, p + 1});
      data.push_back({{"category", i % 2 ? "Chair" : "Table"},
                      {"name", "i" + std::to_string(i)},
                      {"parts_ct", parts},
                      {"assembly_tree", tree},
                      {"connection_relation", conns}});
      for (int s = 0; s < samples; ++s) {
        EdgeSet e;
        for (int a = 0; a < parts; ++a)
          for (int b = a + 1; b < parts; ++b)
            if (gen() % 100 < (b == a + 1 ? 70u : 10u)) e.push_back({a, b});
        predicted[i].push_back(e);
        has[i].push_back(!(i == 3 && s == samples - 1 && samples > 1));  // one missing line
      }
    }
    const Dataset ds = Dataset::parse(data.dump(), "main_data.json");
    std::vector<const Item*> items;
    for (const Item& it : ds.items()) items.push_back(&it);
    std::vector<std::map<std::string, Prediction>> per_sample(samples);
    json spec_items = json::array();
    for (int i = 0; i < n_items; ++i) {
      const std::string id = items[i]->id();
      json truth = json::array(), sampled = json::array();
      for (const Edge& e : items[i]->connections) truth.push_back({e.first, e.second});
      for (int s = 0; s < samples; ++s) {
        if (!has[i][s]) {
          sampled.push_back(nullptr);
          continue;
        }
        per_sample[s][id] = prediction(id, predicted[i][s]);
        json edges = json::array();
        for (const Edge& e : predicted[i][s]) edges.push_back({e.first, e.second});
        sampled.push_back(edges);
      }
      spec_items.push_back({{"truth", truth}, {"samples", sampled}});
    }
    const BootstrapOptions o{999, 11, 0.9};
    const json want = reference({{"case", "samples"},
                                 {"items", spec_items},
                                 {"resamples", o.resamples},
                                 {"seed", o.seed},
                                 {"level", o.level}});
    ASSERT_FALSE(want.is_null());
    const std::string what = "samples=" + std::to_string(samples);
    const SampledScores got = score_samples("m", items, per_sample);
    const Metric f1 = Metric::kF1;
    const auto values = sample_values(got, f1.spec());
    ASSERT_EQ(values.size(), static_cast<std::size_t>(n_items));
    for (int i = 0; i < n_items; ++i)
      for (int s = 0; s < samples; ++s)
        EXPECT_EQ(values[i][s], want["f1"][i][s].get<double>()) << what << " item " << i;
    const Interval mean = bootstrap_two_level(values, o);
    EXPECT_EQ(mean.estimate, want["mean_f1"]["estimate"].get<double>()) << what;
    EXPECT_EQ(mean.low, want["mean_f1"]["low"].get<double>()) << what;
    EXPECT_EQ(mean.high, want["mean_f1"]["high"].get<double>()) << what;
    if (samples > 1) EXPECT_LT(mean.low, mean.high) << what;
    // The mean row's macro F1 is the mean over samples of each sample's mean over items:
    // the same figure summed in another order.
    EXPECT_NEAR(got.mean.overall.f1, mean.estimate, 1e-12) << what;
    EXPECT_NEAR(got.mean.overall.macro.at("f1"), mean.estimate, 1e-12) << what;
    EXPECT_EQ(got.majority.overall.f1, want["majority_f1"].get<double>()) << what;
    EXPECT_EQ(got.best.overall.f1, want["best_f1"].get<double>()) << what;
    EXPECT_NEAR(got.within_item_sd_f1, want["within_item_sd_f1"].get<double>(), 1e-15) << what;
    EXPECT_EQ(got.majority.method, "m+maj");
    EXPECT_EQ(got.best.method, "m+best");
    EXPECT_GE(got.best.overall.f1, got.mean.overall.f1 - 1e-12) << what;
    if (samples == 1) {
      EXPECT_EQ(got.within_item_sd_f1, 0.0);
      EXPECT_EQ(got.majority.overall.f1, got.mean.overall.f1);
    }
  }
}

// A run with three samples in a report: its row is the mean over samples with a two-level
// interval, "+maj" and "+best" follow it, the samples table has its row, and a paired
// test against another run compares per-item means.
TEST(SampledReport, MeanRowMajorityAndBestRowsAndPairedTestsOnItemMeans) {
  const Dataset ds = Dataset::parse(R"([
    {"category": "Chair", "name": "a", "parts_ct": 3, "assembly_tree": [0, 1, 2],
     "connection_relation": [[0, 1], [1, 2]]},
    {"category": "Chair", "name": "b", "parts_ct": 3, "assembly_tree": [0, 1, 2],
     "connection_relation": [[0, 1], [0, 2]]},
    {"category": "Table", "name": "c", "parts_ct": 4, "assembly_tree": [0, 1, 2, 3],
     "connection_relation": [[0, 1], [1, 2], [2, 3]]}])",
                                    "main_data.json");
  std::vector<const Item*> items;
  for (const Item& it : ds.items()) items.push_back(&it);
  rar::Run sampled{"zero-shot", "zero-shot", 0, "", "r"};
  sampled.samples.resize(3);
  const std::vector<std::vector<EdgeSet>> answers{
      {{{0, 1}, {1, 2}}, {{0, 1}}, {{1, 2}}},          // Chair/a
      {{{0, 1}}, {{0, 1}, {0, 2}}, {{0, 1}, {1, 2}}},  // Chair/b
      {{{0, 1}, {1, 2}, {2, 3}}, {{0, 3}}, {{0, 1}, {2, 3}}}};
  for (std::size_t i = 0; i < items.size(); ++i)
    for (int s = 0; s < 3; ++s)
      sampled.samples[s][items[i]->id()] = prediction(items[i]->id(), answers[i][s]);
  sampled.predictions = sampled.samples[0];
  rar::Run other{"chain", "chain", 0, "", "r"};
  for (const Item* it : items) other.predictions[it->id()] = prediction(it->id(), {{0, 1}});
  ReportOptions options;
  options.bootstrap.resamples = 500;
  const Report r = build_report({sampled, other}, 0, items, options);
  ASSERT_EQ(r.methods.size(), 4u);
  EXPECT_EQ(r.methods[0].board.method, "zero-shot");
  EXPECT_EQ(r.methods[0].samples, 3);
  EXPECT_EQ(r.methods[1].board.method, "zero-shot+maj");
  EXPECT_EQ(r.methods[2].board.method, "zero-shot+best");
  EXPECT_EQ(r.methods[3].board.method, "chain");
  const SampledScores s = score_samples("zero-shot", items, sampled.samples);
  const Interval f1 = bootstrap_two_level(sample_values(s, Metric::kF1.spec()), options.bootstrap);
  EXPECT_EQ(r.methods[0].overall.at(Metric::kF1).low, f1.low);
  EXPECT_EQ(r.methods[0].overall.at(Metric::kF1).high, f1.high);
  EXPECT_NEAR(r.methods[0].board.overall.f1, f1.estimate, 1e-12);
  // Chair/a's vote is {0-1, 1-2} (each in two of three), its truth: F1 1.
  EXPECT_EQ(s.majority.items[0].f1, 1.0);
  const Table* table = nullptr;
  for (const Table& t : r.tables)
    if (t.id == "samples") table = &t;
  ASSERT_NE(table, nullptr);
  ASSERT_EQ(table->rows.size(), 1u);
  EXPECT_EQ(table->rows[0][0].text, "zero-shot");
  EXPECT_EQ(table->rows[0][4].value, s.majority.overall.f1);
  EXPECT_EQ(table->rows[0][5].value, s.best.overall.f1);
  // The paired test of zero-shot against chain: the per-item mean F1s against chain's.
  const std::vector<double> means = item_means(sample_values(s, Metric::kF1.spec()));
  std::vector<double> chain;
  for (const ItemScore& x : r.methods[3].board.items) chain.push_back(x.f1);
  const PairedTest want = paired_test(means, chain, options.bootstrap);
  bool found = false;
  for (const PairedTest& t : r.paired)
    if (t.a == "zero-shot" && t.b == "chain" && t.metric == Metric::kF1) {
      found = true;
      EXPECT_EQ(t.mean_a, want.mean_a);
      EXPECT_EQ(t.p_value, want.p_value);
      EXPECT_EQ(t.difference.low, want.difference.low);
    }
  EXPECT_TRUE(found);
}
