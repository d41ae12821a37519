// The statistics of reports: bootstrap intervals cover the truth at about the nominal rate,
// and the paired test finds a planted difference and not a null one.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "rar/report.hpp"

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
