// Bootstrap intervals over items and paired tests between methods. The random stream is a
// fixed generator (splitmix64) mapped to indices by multiply-shift, so results are the same
// on every platform and standard library (std::uniform_int_distribution is not).
#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "rar/report.hpp"

namespace rar {
namespace {

class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() {
    std::uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  // Uniform in [0, n): the bias of multiply-shift is below 2^-57 for n <= 128 items.
  std::size_t below(std::size_t n) {
    return static_cast<std::size_t>((static_cast<unsigned __int128>(next()) * n) >> 64);
  }

 private:
  std::uint64_t state_;
};

double mean(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / v.size();
}

// Linear interpolation between order statistics (R's type 7).
double quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0;
  double pos = q * (sorted.size() - 1);
  std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (pos - lo) * (sorted[hi] - sorted[lo]);
}

// The permutation test draws from a stream independent of the bootstrap's.
constexpr std::uint64_t kPermutationStream = 0x5851f42d4c957f2dULL;

// `r` with low and high at the percentiles of the resampled means that options.level
// leaves on either side.
Interval with_percentile_bounds(Interval r, std::vector<double> means,
                                const BootstrapOptions& options) {
  std::sort(means.begin(), means.end());
  const double alpha = 1.0 - options.level;
  r.low = quantile(means, alpha / 2);
  r.high = quantile(means, 1 - alpha / 2);
  return r;
}

}  // namespace

Interval bootstrap_mean(const std::vector<double>& values, const BootstrapOptions& options) {
  Interval r;
  r.estimate = r.low = r.high = mean(values);
  if (values.size() < 2 || options.resamples < 1) return r;
  SplitMix64 rng(options.seed);
  const std::size_t n = values.size();
  std::vector<double> means(options.resamples);
  for (double& m : means) {
    double sum = 0;
    for (std::size_t i = 0; i < n; ++i) sum += values[rng.below(n)];
    m = sum / n;
  }
  return with_percentile_bounds(r, std::move(means), options);
}

Interval bootstrap_two_level(const std::vector<std::vector<double>>& values,
                             const BootstrapOptions& options) {
  auto item_mean = [](const std::vector<double>& v) { return mean(v); };
  Interval r;
  double total = 0;
  for (const auto& v : values) total += item_mean(v);
  r.estimate = r.low = r.high = values.empty() ? 0.0 : total / values.size();
  if (values.size() < 2 || options.resamples < 1) return r;
  SplitMix64 rng(options.seed);
  const std::size_t n = values.size();
  std::vector<double> means(options.resamples);
  for (double& m : means) {
    double sum = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const std::vector<double>& v = values[rng.below(n)];
      if (v.size() == 1) {  // one sample: no second draw, as bootstrap_mean
        sum += v[0];
        continue;
      }
      double s = 0;
      for (std::size_t k = 0; k < v.size(); ++k) s += v[rng.below(v.size())];
      sum += v.empty() ? 0.0 : s / v.size();
    }
    m = sum / n;
  }
  return with_percentile_bounds(r, std::move(means), options);
}

const MetricSpec& Metric::spec() const {
  if (const MetricSpec* m = find_metric(key)) return *m;
  throw std::out_of_range("no metric '" + std::string(key) + "' in the metric table");
}

const std::vector<Metric>& all_metrics() {
  static const std::vector<Metric> metrics = [] {
    std::vector<Metric> m;
    for (const MetricSpec& spec : metric_table()) m.push_back(Metric{spec.key});
    return m;
  }();
  return metrics;
}

std::string metric_key(Metric m) { return m.spec().key; }
std::string metric_label(Metric m) { return m.spec().label; }
double metric_value(const ItemScore& s, Metric m) { return m.spec().item_value(s); }
double metric_value(const Aggregate& a, Metric m) { return a.macro.at(m.spec().key); }

std::vector<double> metric_values(const std::vector<ItemScore>& scores, Metric m) {
  std::vector<double> v;
  v.reserve(scores.size());
  for (const auto& s : scores) v.push_back(metric_value(s, m));
  return v;
}

PairedTest paired_test(const std::vector<double>& a, const std::vector<double>& b,
                       const BootstrapOptions& options) {
  if (a.size() != b.size())
    throw std::invalid_argument("paired_test: the two methods must cover the same items");
  PairedTest t;
  t.items = static_cast<int>(a.size());
  t.mean_a = mean(a);
  t.mean_b = mean(b);
  std::vector<double> diff(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) diff[i] = a[i] - b[i];
  t.difference = bootstrap_mean(diff, options);

  // Under the null hypothesis the two methods are exchangeable on each item, so each
  // difference is as likely to have either sign: flip signs at random and see how often
  // the mean is at least as far from 0 as the one observed.
  const double observed = std::fabs(mean(diff));
  const double tolerance = 1e-12 * (1.0 + observed);  // ties count as "at least as far"
  SplitMix64 rng(options.seed ^ kPermutationStream);
  long extreme = 0;
  for (int r = 0; r < options.resamples; ++r) {
    double sum = 0;
    for (std::size_t i = 0; i < diff.size(); i += 64) {
      std::uint64_t bits = rng.next();
      for (std::size_t j = i; j < std::min(diff.size(), i + 64); ++j, bits >>= 1)
        sum += (bits & 1) ? diff[j] : -diff[j];
    }
    if (std::fabs(sum / std::max<std::size_t>(1, diff.size())) >= observed - tolerance) ++extreme;
  }
  t.p_value = (1.0 + extreme) / (1.0 + options.resamples);
  return t;
}

}  // namespace rar
