// The statistics of reports: bootstrap intervals cover the truth at about the nominal rate,
// and the paired test finds a planted difference and not a null one; known values worked by
// hand (a percentile interval on a fixed resample set, exact sign-flip p-values of tiny n),
// and every figure equal to the last bit to an independent implementation of the same
// definitions (tests/report/bootstrap_reference.py, Python's standard library).
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <random>

#include "rar/report.hpp"
#include "support.hpp"

using namespace rar;

namespace {

// Per-item figures in [0, 1] from a skewed distribution with known mean 1/3 (U^2), like
// F1 values piling up near 0 and 1.
std::vector<double> skewed_sample(std::mt19937_64& gen, int n) {
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> v(n);
  for (double& x : v) x = std::pow(u(gen), 2);
  return v;
}

}  // namespace

TEST(Bootstrap, IntervalCoversTheTrueMeanAtAboutTheNominalRate) {
  std::mt19937_64 gen(42);
  const int datasets = 200;
  int covered = 0;
  for (int d = 0; d < datasets; ++d) {
    auto v = skewed_sample(gen, 100);
    BootstrapOptions o{2000, static_cast<std::uint64_t>(d + 1), 0.95};
    Interval i = bootstrap_mean(v, o);
    EXPECT_LE(i.low, i.estimate);
    EXPECT_GE(i.high, i.estimate);
    if (i.low <= 1.0 / 3 && 1.0 / 3 <= i.high) ++covered;
  }
  const double coverage = double(covered) / datasets;
  EXPECT_GE(coverage, 0.90) << covered << " of " << datasets;
  EXPECT_LE(coverage, 0.99) << covered << " of " << datasets;
}

TEST(Bootstrap, NarrowerLevelGivesNarrowerInterval) {
  std::mt19937_64 gen(7);
  auto v = skewed_sample(gen, 80);
  Interval wide = bootstrap_mean(v, {4000, 3, 0.95});
  Interval narrow = bootstrap_mean(v, {4000, 3, 0.50});
  EXPECT_LT(narrow.high - narrow.low, wide.high - wide.low);
  EXPECT_GT(wide.high - wide.low, 0.0);
}

TEST(Bootstrap, SeededAndDeterministic) {
  std::mt19937_64 gen(1);
  auto v = skewed_sample(gen, 50);
  Interval a = bootstrap_mean(v, {1000, 11, 0.95});
  Interval b = bootstrap_mean(v, {1000, 11, 0.95});
  Interval c = bootstrap_mean(v, {1000, 12, 0.95});
  EXPECT_EQ(a.low, b.low);
  EXPECT_EQ(a.high, b.high);
  EXPECT_TRUE(a.low != c.low || a.high != c.high);
}

TEST(Bootstrap, DegenerateInputs) {
  Interval empty = bootstrap_mean({}, {});
  EXPECT_EQ(empty.estimate, 0.0);
  Interval one = bootstrap_mean({0.4}, {});
  EXPECT_DOUBLE_EQ(one.low, 0.4);
  EXPECT_DOUBLE_EQ(one.high, 0.4);
  Interval constant = bootstrap_mean(std::vector<double>(30, 0.7), {500, 1, 0.95});
  EXPECT_DOUBLE_EQ(constant.low, 0.7);
  EXPECT_DOUBLE_EQ(constant.high, 0.7);
}

TEST(PairedTest, FindsAPlantedDifference) {
  std::mt19937_64 gen(5);
  std::normal_distribution<double> noise(0, 0.15);
  auto base = skewed_sample(gen, 100);
  std::vector<double> a = base, b = base;
  for (std::size_t i = 0; i < a.size(); ++i) {
    a[i] = base[i] + 0.08 + noise(gen);  // method A is better by 0.08 on average
    b[i] = base[i] + noise(gen);
  }
  PairedTest t = paired_test(a, b, {10000, 1, 0.95});
  EXPECT_LT(t.p_value, 0.05);
  EXPECT_GT(t.difference.low, 0.0);  // the interval excludes no difference
  EXPECT_NEAR(t.difference.estimate, t.mean_a - t.mean_b, 1e-12);
  // The test is two-sided: swapping the methods gives the same p.
  PairedTest swapped = paired_test(b, a, {10000, 1, 0.95});
  EXPECT_LT(swapped.p_value, 0.05);
  EXPECT_LT(swapped.difference.high, 0.0);
}

TEST(PairedTest, DoesNotFindANullDifference) {
  std::normal_distribution<double> noise(0, 0.15);
  int not_significant = 0, interval_has_zero = 0;
  const int seeds = 40;
  for (int s = 0; s < seeds; ++s) {
    std::mt19937_64 gen(1000 + s);
    auto base = skewed_sample(gen, 100);
    std::vector<double> a(base.size()), b(base.size());
    for (std::size_t i = 0; i < base.size(); ++i) {
      a[i] = base[i] + noise(gen);  // same distribution on every item
      b[i] = base[i] + noise(gen);
    }
    PairedTest t = paired_test(a, b, {2000, static_cast<std::uint64_t>(s), 0.95});
    if (t.p_value > 0.05) ++not_significant;
    if (t.difference.low <= 0 && 0 <= t.difference.high) ++interval_has_zero;
  }
  // At the 5% level about 38 of 40 should not be significant; allow sampling noise.
  EXPECT_GE(not_significant, 34) << not_significant << " of " << seeds;
  EXPECT_GE(interval_has_zero, 34) << interval_has_zero << " of " << seeds;
}

TEST(PairedTest, IdenticalMethodsHavePOne) {
  std::vector<double> a{0.1, 0.5, 0.9, 0.3};
  PairedTest t = paired_test(a, a, {1000, 1, 0.95});
  EXPECT_DOUBLE_EQ(t.p_value, 1.0);
  EXPECT_DOUBLE_EQ(t.difference.estimate, 0.0);
}

TEST(PairedTest, RejectsMismatchedItems) {
  EXPECT_THROW(paired_test({0.1, 0.2}, {0.1}, {}), std::invalid_argument);
}

namespace {

// The reference implementation's answer for `spec` (a JSON object, see the script's
// docstring); null when python3 cannot be run here.
nlohmann::json reference(const nlohmann::json& spec) {
  const std::string script = std::string(RAR_SOURCE_DIR) + "/tests/report/bootstrap_reference.py";
  std::string arg = spec.dump();
  auto r = rar::test::run_command("python3 '" + script + "' '" + arg + "'");
  if (r.exit_code != 0) {
    ADD_FAILURE() << "bootstrap_reference.py failed: " << r.out;
    return nullptr;
  }
  return nlohmann::json::parse(r.out);
}

bool have_python() { return rar::test::run_command("python3 -c 'pass'").exit_code == 0; }

}  // namespace

// The interval is the 2.5 % and 97.5 % quantiles (R's type 7) of the resample means. With
// seed 1 the five resamples of four items draw the indices (splitmix64, multiply-shift;
// printed by `bootstrap_reference.py '{"case": "bootstrap", "values": [0, 0.25, 0.5, 1],
// "resamples": 5, "seed": 1, "with_resamples": true}'`)
//   {2,2,3,1} -> (0.5+0.5+1+0.25)/4 = 0.5625     {1,3,3,2} -> (0.25+1+1+0.5)/4 = 0.6875
//   {1,3,1,2} -> (0.25+1+0.25+0.5)/4 = 0.5       {1,2,1,0} -> (0.25+0.5+0.25+0)/4 = 0.25
//   {2,3,2,3} -> (0.5+1+0.5+1)/4 = 0.75
// sorted 0.25, 0.5, 0.5625, 0.6875, 0.75; low at position 0.025 * 4 = 0.1:
// 0.25 + 0.1 * (0.5 - 0.25) = 0.275; high at 0.975 * 4 = 3.9: 0.6875 + 0.9 * 0.0625 = 0.74375.
TEST(Bootstrap, PercentileIntervalOfAFixedResampleSetWorkedByHand) {
  Interval i = bootstrap_mean({0.0, 0.25, 0.5, 1.0}, {5, 1, 0.95});
  EXPECT_DOUBLE_EQ(i.estimate, 0.4375);
  EXPECT_DOUBLE_EQ(i.low, 0.275);
  EXPECT_DOUBLE_EQ(i.high, 0.74375);
  // At level 0.5 the quartiles: positions 1 and 3, order statistics themselves.
  Interval q = bootstrap_mean({0.0, 0.25, 0.5, 1.0}, {5, 1, 0.5});
  EXPECT_DOUBLE_EQ(q.low, 0.5);
  EXPECT_DOUBLE_EQ(q.high, 0.6875);
}

// d = a - b = (0.75, 0.25, 0.25, -0.25), observed mean 0.25 (sum 1). Of the 16 sign
// patterns, those with |sum| >= 1: the sign of 0.75 with k = the sum of the other three
// signs (each times 0.25) gives |0.75 + 0.25 k| >= 1 for k = 3 (1 pattern) and k = 1 (3
// patterns), and as many with every sign flipped: 8 of 16, so the exact p is 0.5. The test
// draws 20,000 random flips instead of enumerating: 10,071 of them are extreme (the script),
// p = 10,072 / 20,001, within two standard errors (0.0035 each) of the exact 0.5.
TEST(PairedTest, SignFlipPOfTinyNAgreesWithTheExactPermutationP) {
  const std::vector<double> a{1.0, 0.5, 1.0, 0.25}, b{0.25, 0.25, 0.75, 0.5};
  PairedTest t = paired_test(a, b, {20000, 1, 0.95});
  EXPECT_EQ(t.items, 4);
  EXPECT_DOUBLE_EQ(t.mean_a, 0.6875);
  EXPECT_DOUBLE_EQ(t.mean_b, 0.4375);
  EXPECT_DOUBLE_EQ(t.difference.estimate, 0.25);
  EXPECT_DOUBLE_EQ(t.p_value, 10072.0 / 20001.0);
  EXPECT_NEAR(t.p_value, 0.5, 2 * 0.0035);

  // Every difference of one sign, n = 3, d = (0.5, 0.25, 0.25): only the two patterns of
  // one sign reach |sum| = 1, so the exact p is 2/8 = 0.25.
  PairedTest one_sided = paired_test({0.5, 0.5, 0.75}, {0.0, 0.25, 0.5}, {20000, 3, 0.95});
  EXPECT_NEAR(one_sided.p_value, 0.25, 3 * std::sqrt(0.25 * 0.75 / 20000));
  // The smallest p this test can give: n = 1 has two patterns, both extreme (p = 1); with
  // all differences equal and n = 12, 2 of 4096 patterns: p near 1/2048.
  PairedTest twelve =
      paired_test(std::vector<double>(12, 1.0), std::vector<double>(12, 0.0), {20000, 1, 0.95});
  EXPECT_LT(twelve.p_value, 0.002);
  EXPECT_GE(twelve.p_value, 1.0 / 20001);
}

// docs/METRICS.md: "a pair that differs on a single item has p = 1": every sign flip of
// (0, 0, 0.4, 0, 0) has |mean| = 0.08, the observed one, so every resample is extreme.
TEST(PairedTest, APairThatDiffersOnASingleItemHasPOne) {
  const std::vector<double> a{0.5, 0.2, 0.9, 0.1, 1.0}, b{0.5, 0.2, 0.5, 0.1, 1.0};
  PairedTest t = paired_test(a, b, {1000, 1, 0.95});
  EXPECT_EQ(t.p_value, 1.0);
  EXPECT_NEAR(t.difference.estimate, 0.08, 1e-15);
  // The interval: resamples that miss item 2 have mean 0, those that draw it once 0.08 ...
  EXPECT_EQ(t.difference.low, 0.0);
  EXPECT_GT(t.difference.high, 0.0);
}

// Two-sided: b against a flips every difference's sign, so the same flips give the same
// |mean|s (p is equal to the bit) and the interval is mirrored.
TEST(PairedTest, SwappingTheMethodsKeepsPAndMirrorsTheInterval) {
  std::mt19937_64 gen(9);
  auto a = skewed_sample(gen, 37), b = skewed_sample(gen, 37);
  for (std::uint64_t seed : {1u, 2u, 77u}) {
    PairedTest ab = paired_test(a, b, {3000, seed, 0.95});
    PairedTest ba = paired_test(b, a, {3000, seed, 0.95});
    EXPECT_EQ(ab.p_value, ba.p_value) << seed;
    EXPECT_EQ(ab.mean_a, ba.mean_b);
    EXPECT_NEAR(ab.difference.estimate, -ba.difference.estimate, 1e-15);
    EXPECT_NEAR(ab.difference.low, -ba.difference.high, 1e-12) << seed;
    EXPECT_NEAR(ab.difference.high, -ba.difference.low, 1e-12) << seed;
  }
}

// The C++ figures equal those of the independent script to the last bit: intervals of
// several sizes and levels, and paired tests across the 64-item boundary of the flip words.
TEST(Statistics, EqualToAnIndependentImplementationOfTheSameDefinitions) {
  if (!have_python()) {
    if (rar::test::in_ci()) FAIL() << "python3 is needed for bootstrap_reference.py";
    GTEST_SKIP() << "no python3";
  }
  ASSERT_EQ(rar::test::run_command("python3 '" + std::string(RAR_SOURCE_DIR) +
                                   "/tests/report/bootstrap_reference.py' --self-test")
                .out,
            "ok\n");
  std::mt19937_64 gen(2024);
  struct Case {
    int n, resamples;
    std::uint64_t seed;
    double level;
    std::vector<double> a, b;
  };
  std::vector<Case> cases{{2, 7, 1, 0.95},    {5, 1000, 1, 0.95},         {13, 999, 42, 0.9},
                          {64, 300, 5, 0.95}, {70, 500, 123456789, 0.95}, {130, 200, 3, 0.8}};
  nlohmann::json specs = nlohmann::json::array();  // one run of the script for all of them
  for (Case& c : cases) {
    c.a = skewed_sample(gen, c.n);
    c.b = skewed_sample(gen, c.n);
    nlohmann::json common = {{"resamples", c.resamples}, {"seed", c.seed}, {"level", c.level}};
    nlohmann::json boot = common, paired = common;
    boot["case"] = "bootstrap";
    boot["values"] = c.a;
    paired["case"] = "paired";
    paired["a"] = c.a;
    paired["b"] = c.b;
    specs.push_back(boot);
    specs.push_back(paired);
  }
  const nlohmann::json answers = reference(specs);
  ASSERT_TRUE(answers.is_array());
  ASSERT_EQ(answers.size(), 2 * cases.size());
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const Case& c = cases[k];
    const std::string what = "n=" + std::to_string(c.n) + " seed=" + std::to_string(c.seed);
    const nlohmann::json& boot = answers[2 * k];
    Interval i = bootstrap_mean(c.a, {c.resamples, c.seed, c.level});
    EXPECT_EQ(i.estimate, boot["estimate"].get<double>()) << what;
    EXPECT_EQ(i.low, boot["low"].get<double>()) << what;
    EXPECT_EQ(i.high, boot["high"].get<double>()) << what;

    const nlohmann::json& want = answers[2 * k + 1];
    PairedTest t = paired_test(c.a, c.b, {c.resamples, c.seed, c.level});
    EXPECT_EQ(t.p_value, want["p_value"].get<double>()) << what;
    EXPECT_EQ(t.mean_a, want["mean_a"].get<double>()) << what;
    EXPECT_EQ(t.difference.estimate, want["difference"]["estimate"].get<double>()) << what;
    EXPECT_EQ(t.difference.low, want["difference"]["low"].get<double>()) << what;
    EXPECT_EQ(t.difference.high, want["difference"]["high"].get<double>()) << what;
  }
  // The hand-worked cases above, from the script too.
  nlohmann::json fixed = reference({{"case", "bootstrap"},
                                    {"values", {0.0, 0.25, 0.5, 1.0}},
                                    {"resamples", 5},
                                    {"seed", 1},
                                    {"level", 0.95},
                                    {"with_resamples", true}});
  ASSERT_FALSE(fixed.is_null());
  EXPECT_EQ(fixed["indices"],
            nlohmann::json::parse("[[2, 2, 3, 1], [1, 3, 3, 2], [1, 3, 1, 2], [1, 2, 1, 0], "
                                  "[2, 3, 2, 3]]"));
  EXPECT_EQ(fixed["low"].get<double>(), bootstrap_mean({0.0, 0.25, 0.5, 1.0}, {5, 1, 0.95}).low);
  nlohmann::json tiny = reference({{"case", "paired"},
                                   {"a", {1.0, 0.5, 1.0, 0.25}},
                                   {"b", {0.25, 0.25, 0.75, 0.5}},
                                   {"resamples", 20000},
                                   {"seed", 1}});
  ASSERT_FALSE(tiny.is_null());
  EXPECT_EQ(tiny["extreme"], 10071);
}
