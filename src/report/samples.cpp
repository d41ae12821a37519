// The "samples" table (run --samples N > 1; docs/METRICS.md, "Repeated samples"), which a
// run's tables and a report both show.
#include <fmt/format.h>

#include "rar/report.hpp"

namespace rar {

SampleRow sample_row(const SampledScores& scores, const BootstrapOptions& options) {
  SampleRow row;
  row.config = scores.method;
  row.samples = scores.samples;
  row.mean_f1 = bootstrap_two_level(sample_values(scores, Metric::kF1.spec()), options);
  row.within_item_sd_f1 = scores.within_item_sd_f1;
  row.majority_f1 = scores.majority.overall.f1;
  row.best_f1 = scores.best.overall.f1;
  return row;
}

std::optional<Table> samples_table(const std::vector<SampleRow>& rows) {
  if (rows.empty()) return std::nullopt;
  Table t{"samples",
          "Repeated samples",
          {"Config", "Samples", "Mean F1 [95% CI]", "Within-item SD of F1", "Majority-vote F1",
           "Best-of-N F1 (upper bound)"},
          {},
          "Mean F1: the mean over items of each item's mean F1 over its samples (the config's "
          "row in the main table), with a two-level percentile bootstrap interval (items "
          "resampled, then samples within each drawn item). Within-item SD: the square root of "
          "the mean over items of each item's sample variance of F1. Majority vote "
          "(the +maj row): the edges predicted in more than half of an item's samples, scored "
          "as one prediction. Best-of-N (the +best row): each item's sample of highest F1; it "
          "picks with the ground truth, so it is an upper bound, not a method."};
  for (const SampleRow& r : rows)
    t.rows.push_back({r.config, TableCell::count(r.samples),
                      TableCell::interval(r.mean_f1.estimate, r.mean_f1.low, r.mean_f1.high,
                                          fmt::format("{} [{}, {}]", fmt3(r.mean_f1.estimate),
                                                      fmt3(r.mean_f1.low), fmt3(r.mean_f1.high))),
                      TableCell::number(r.within_item_sd_f1, fmt3(r.within_item_sd_f1)),
                      TableCell::number(r.majority_f1, fmt3(r.majority_f1)),
                      TableCell::number(r.best_f1, fmt3(r.best_f1))});
  return t;
}

}  // namespace rar
