// The tables of `rar-eval predictors sweep|contacts`: the geometric predictor's threshold
// curve, and the pairs where the meshes and the annotation disagree.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "rar/report.hpp"

namespace rar {
namespace {

std::string skipped_note(const DistanceRun& run) {
  if (run.skipped.empty()) return "";
  std::string names;
  for (const auto& [id, reason] : run.skipped) names += (names.empty() ? "" : ", ") + id;
  return fmt::format(
      " {} items skipped (a mesh could not be read; in no contact, scored as empty "
      "predictions): {}.",
      run.skipped.size(), names);
}

}  // namespace

Table geometric_sweep_table(const std::vector<const Item*>& items, const DistanceRun& run) {
  const auto curve = sweep_thresholds(items, run.distances, geometric_sweep_fractions());
  std::size_t best = 0;
  for (std::size_t k = 0; k < curve.size(); ++k)
    if (curve[k].score.overall.f1 > curve[best].score.overall.f1) best = k;
  Table t;
  t.id = "geometric_sweep";
  t.title = "Geometric contact predictor: threshold sweep";
  t.columns = {"Threshold"};
  for (const MetricSpec& m : metric_table()) t.columns.push_back(m.label);
  t.columns.insert(t.columns.end(), {"TP", "FP", "FN", ""});
  for (std::size_t k = 0; k < curve.size(); ++k) {
    const Aggregate& a = curve[k].score.overall;
    std::string mark = k == best ? "best F1" : "";
    if (curve[k].fraction == kGeometricThreshold)
      mark += std::string(mark.empty() ? "" : ", ") + "default";
    TableRow row{TableCell::number(curve[k].fraction, fmt::format("{:g}", curve[k].fraction))};
    for (const MetricSpec& m : metric_table()) row.push_back(metric_cell(m, a.macro.at(m.key)));
    row.insert(row.end(),
               {TableCell::count(a.tp), TableCell::count(a.fp), TableCell::count(a.fn), mark});
    t.rows.push_back(std::move(row));
  }
  double diag_sum = 0;
  for (const auto& d : run.distances) diag_sum += d.diagonal;
  t.note = fmt::format(
      "Threshold: surface distance as a fraction of the item's bounding-box diagonal (mean "
      "diagonal {:.3f} m over {} items). Macro averages over items. The geometric predictor "
      "sees the assembled poses: a dataset reference, not a rival to the VLM methods.",
      diag_sum / std::max<std::size_t>(1, run.distances.size()), items.size());
  t.note += skipped_note(run);
  return t;
}

std::vector<Table> contact_tables(const std::vector<const Item*>& items, const DistanceRun& run,
                                  double threshold, int worst) {
  std::vector<std::size_t> order(items.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::vector<ItemScore> scores;
  for (std::size_t k = 0; k < items.size(); ++k)
    scores.push_back(score_item(*items[k], contacts_within(run.distances[k], threshold)));
  if (worst > 0) {
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return scores[a].f1 < scores[b].f1; });
    order.resize(std::min<std::size_t>(order.size(), worst));
  }
  Table t;
  t.id = "contact_disagreements";
  t.title = fmt::format("Geometry vs annotation at threshold {:g} of the diagonal", threshold);
  t.columns = {"Item", "F1", "Pair", "Kind", "Distance (mm*)", "Fraction"};
  for (std::size_t k : order) {
    const Item& item = *items[k];
    const PairDistances& d = run.distances[k];
    for (const auto& c : contact_disagreements(item, d, threshold)) {
      const bool missing =
          std::count(d.missing_parts.begin(), d.missing_parts.end(), c.pair.first) ||
          std::count(d.missing_parts.begin(), d.missing_parts.end(), c.pair.second);
      const std::string kind =
          c.in_truth ? (missing ? "truth, part has no mesh" : "truth, far") : "close, not truth";
      const bool far = !std::isfinite(c.fraction);
      const double mm = c.fraction * d.diagonal * 1000;
      t.rows.push_back({item.id(), TableCell::number(scores[k].f1, fmt3(scores[k].f1)),
                        fmt::format("{}-{}", c.pair.first, c.pair.second), kind,
                        far ? TableCell::none(fmt::format("> {:.1f}", d.cap * 1000))
                            : TableCell::number(mm, fmt::format("{:.1f}", mm)),
                        far ? TableCell::none(fmt::format("> {:g}", ContactOptions{}.cap_fraction))
                            : TableCell::number(c.fraction, fmt::format("{:.4f}", c.fraction))});
    }
  }
  t.note =
      "truth, far: an annotated connection whose parts do not come within the threshold "
      "(hidden fastener, annotation error or missing mesh). close, not truth: parts that "
      "touch but are not annotated as connected. * mesh units x 1000: millimetres if the "
      "meshes are in metres, as the dataset README says (docs/METRICS.md doubts it). Beyond "
      "the cap (>): null in JSON." +
      skipped_note(run);
  Table swaps;
  swaps.id = "label_swaps";
  swaps.title = "Part-id swaps in the annotation that reconcile it with the geometry";
  swaps.columns = {"Item", "Swap", "F1 before", "F1 after"};
  for (std::size_t k : order)
    for (const auto& s : label_swaps(*items[k], run.distances[k], threshold))
      swaps.rows.push_back({items[k]->id(), fmt::format("{} <-> {}", s.a, s.b),
                            TableCell::number(s.f1_before, fmt3(s.f1_before)),
                            TableCell::number(s.f1_after, fmt3(s.f1_after))});
  swaps.note =
      "Greedy: the best single swap first, at most 3, each raising the item's geometric F1 by "
      ">= 0.05. Evidence that two part labels (or mesh files) are swapped.";
  return {t, swaps};
}

}  // namespace rar
