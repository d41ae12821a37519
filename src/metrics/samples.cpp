// The sample reducers of run --samples (docs/METRICS.md, "Repeated samples"): mean over
// samples, within-item standard deviation, majority vote and best-of-N. The report's
// two-level interval over the same values is bootstrap_two_level (src/report/bootstrap.cpp).
#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "rar/metrics.hpp"

namespace rar {
namespace {

// Sums aggregates (divide() then makes the macro figures means; micro totals stay sums).
void add_to(Aggregate& sum, const Aggregate& a) {
  sum.items = a.items;
  sum.precision += a.precision;
  sum.recall += a.recall;
  sum.f1 += a.f1;
  sum.exact += a.exact;
  sum.mcc += a.mcc;
  sum.tp += a.tp;
  sum.fp += a.fp;
  sum.fn += a.fn;
  for (const auto& [k, v] : a.macro) sum.macro[k] += v;
}

void divide(Aggregate& a, int n) {
  for (double* m : {&a.precision, &a.recall, &a.f1, &a.exact, &a.mcc}) *m /= n;
  for (auto& [k, v] : a.macro) v /= n;
}

Scoreboard mean_board(const std::string& method, const std::vector<Scoreboard>& boards) {
  Scoreboard m = boards.front();
  m.method = method;
  m.overall = {};
  m.by_category.clear();
  m.by_bucket.clear();
  for (const Scoreboard& b : boards) {
    add_to(m.overall, b.overall);
    for (const auto& [k, a] : b.by_category) add_to(m.by_category[k], a);
    for (const auto& [k, a] : b.by_bucket) add_to(m.by_bucket[k], a);
  }
  const int n = static_cast<int>(boards.size());
  divide(m.overall, n);
  for (auto& [k, a] : m.by_category) divide(a, n);
  for (auto& [k, a] : m.by_bucket) divide(a, n);
  return m;
}

}  // namespace

Prediction majority_vote(const std::vector<const Prediction*>& samples) {
  Prediction out;
  std::map<Edge, int> votes;
  for (const Prediction* p : samples) {
    if (!p) continue;  // a missing sample votes for no edge
    if (out.item.empty()) out.item = p->item;
    for (const Edge& e : p->edges) ++votes[e];
  }
  for (const auto& [e, n] : votes)
    if (2 * n > static_cast<int>(samples.size())) out.edges.push_back(e);  // sorted: map order
  return out;
}

SampledScores score_samples(const std::string& method, const std::vector<const Item*>& items,
                            const std::vector<std::map<std::string, Prediction>>& per_sample) {
  if (per_sample.empty()) throw std::invalid_argument("score_samples: no sample");
  SampledScores s;
  s.method = method;
  s.samples = static_cast<int>(per_sample.size());
  for (const auto& predictions : per_sample)
    s.per_sample.push_back(score_method(method, items, predictions));
  s.mean = mean_board(method, s.per_sample);

  std::map<std::string, Prediction> majority, best;
  double variance_sum = 0;
  for (std::size_t i = 0; i < items.size(); ++i) {
    const std::string id = items[i]->id();
    std::vector<const Prediction*> votes;
    bool any = false;
    std::size_t best_sample = 0;
    double mean_f1 = 0;
    for (std::size_t k = 0; k < per_sample.size(); ++k) {
      auto it = per_sample[k].find(id);
      votes.push_back(it == per_sample[k].end() ? nullptr : &it->second);
      any |= it != per_sample[k].end();
      const double f1 = s.per_sample[k].items[i].f1;
      mean_f1 += f1;
      if (f1 > s.per_sample[best_sample].items[i].f1) best_sample = k;
    }
    if (any) {  // an item with no sample at all stays missing in both
      Prediction m = majority_vote(votes);
      m.item = id;
      majority[id] = std::move(m);
      auto it = per_sample[best_sample].find(id);
      best[id] = it == per_sample[best_sample].end() ? Prediction{id, {}} : it->second;
    }
    if (s.samples > 1) {
      mean_f1 /= s.samples;
      double ss = 0;
      for (const Scoreboard& b : s.per_sample)
        ss += (b.items[i].f1 - mean_f1) * (b.items[i].f1 - mean_f1);
      variance_sum += ss / (s.samples - 1);
    }
  }
  s.majority = score_method(method + "+maj", items, majority);
  s.best = score_method(method + "+best", items, best);
  if (s.samples > 1 && !items.empty()) s.within_item_sd_f1 = std::sqrt(variance_sum / items.size());
  return s;
}

std::vector<std::vector<double>> sample_values(const SampledScores& scores, const MetricSpec& m) {
  std::vector<std::vector<double>> out;
  if (scores.per_sample.empty()) return out;
  out.resize(scores.per_sample.front().items.size());
  for (const Scoreboard& b : scores.per_sample)
    for (std::size_t i = 0; i < b.items.size(); ++i) out[i].push_back(m.item_value(b.items[i]));
  return out;
}

std::vector<double> item_means(const std::vector<std::vector<double>>& values) {
  std::vector<double> out;
  for (const auto& v : values) {
    double sum = 0;
    for (double x : v) sum += x;
    out.push_back(v.empty() ? 0.0 : sum / static_cast<double>(v.size()));
  }
  return out;
}

}  // namespace rar
