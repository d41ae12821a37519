// Scoring predicted connection sets against the ground truth, as the paper does (macro
// average over items) plus what it lacks: micro totals, the Matthews correlation over all
// n(n-1)/2 candidate pairs, and breakdowns by category and part-count bucket.
//
// Empty-set conventions (docs/METRICS.md):
//   precision = 0 when nothing is predicted; recall = 0 when nothing is true (never
//   happens on IKEA-Manual, every item has >= 1 connection); F1 = 0 when P + R = 0;
//   exact = predicted set equals the true set; MCC = 0 when any marginal is empty.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "rar/dataset.hpp"

namespace rar {

// A prediction as read or parsed, before it is checked against an item.
struct RawPrediction {
  std::string item;                          // "Category/name"
  std::vector<std::pair<long, long>> pairs;  // as given: may be out of range, loops, dupes
  std::string config;                        // the line's "config" label; "" when none
  std::string where;                         // "file:line" it was read from
};

// A prediction checked against its item: edges normalized and unique, the rest counted.
struct Prediction {
  std::string item;
  EdgeSet edges;
  int out_of_range = 0;  // pairs naming a part id outside [0, n)
  int self_loops = 0;    // pairs (i, i)
  int duplicates = 0;    // pairs given more than once, in either order
};

// Validates raw pairs against n parts; never throws.
Prediction validate_prediction(const RawPrediction& raw, int parts_ct);

struct ItemScore {
  std::string item;
  std::string category;
  int parts_ct = 0;
  long tp = 0, fp = 0, fn = 0, tn = 0;  // over the n(n-1)/2 candidate pairs
  double precision = 0, recall = 0, f1 = 0, mcc = 0;
  bool exact = false;
  bool missing = false;  // no prediction was given: scored as empty
};

ItemScore score_item(const Item& item, const EdgeSet& predicted);

// ---------------------------------------------------------------------------------------
// The metric table: the per-item metrics that the results tables (`score`, the runner's
// tables.md), the report (main results, k ablation, paired tests, numbers.csv, report.json),
// the regression gate, the bootstrap and the runner's per-item "metrics" iterate, in table
// order. A new metric is one entry of metric_table() (src/metrics/metrics.cpp): its
// per-item value from an ItemScore (tp, fp, fn, tn, parts_ct are there); its overall figure is
// the macro mean over items, as every figure of the paper's tables.
struct MetricSpec {
  const char* key;    // "f1": JSON fields, CSV rows, baseline cells, the paper's figures
  const char* label;  // "F1": column headers
  double (*item_value)(const ItemScore&);  // per item; overall = mean over items
  bool percent = false;                    // shown as a percentage (exact: "8.8%"), else 0.000
  bool higher_is_better = true;            // the gate fails a drop, or when false a rise
  bool binary = false;                     // per item a yes/no: per-item JSON writes a bool
  bool in_paper = false;                   // the paper reports it: the report shows a Paper column
  bool paired = false;                     // the report's paired tests compare methods on it
};
const std::vector<MetricSpec>& metric_table();
const MetricSpec* find_metric(std::string_view key);  // nullptr when not in the table
// Every metric of the table for one item, {key: value}, a binary one as a bool: the
// per-item figures of `score --format json`, report.json and the results' "metrics".
nlohmann::json item_metrics_json(const ItemScore& s);

// Macro means over items, micro totals, and how many items they cover.
struct Aggregate {
  int items = 0;
  double precision = 0, recall = 0, f1 = 0, exact = 0, mcc = 0;  // macro; exact is a share
  long tp = 0, fp = 0, fn = 0;                                   // micro totals
  std::map<std::string, double> macro;  // every metric_table() figure, by key: macro mean
  long predicted() const { return tp + fp; }
  long truth() const { return tp + fn; }
};

Aggregate aggregate(const std::vector<ItemScore>& scores);

// A method's scores over a dataset with the paper's breakdowns.
struct Scoreboard {
  std::string method;
  std::vector<ItemScore> items;  // dataset order
  Aggregate overall;
  std::map<std::string, Aggregate> by_category;
  std::map<std::string, Aggregate> by_bucket;            // keys from part_bucket_names()
  std::vector<std::string> missing_items;                // scored as empty predictions
  int out_of_range = 0, self_loops = 0, duplicates = 0;  // summed over items
};

// Scores `predictions` (keyed by item id) on `items`; items with no prediction count as
// empty predictions and are listed in missing_items.
Scoreboard score_method(const std::string& method, const std::vector<const Item*>& items,
                        const std::map<std::string, Prediction>& predictions);

// How a JSONL reader treats a line that is not JSON.
enum class MalformedLines {
  // Only an unterminated last line (what a crash mid-append leaves) is skipped, with a
  // warning; any other is a DataError naming file, line and the parser's reason. For
  // files people write: predictions.
  kTornLastOnly,
  // Every such line is skipped with a warning. For results files that rar-eval appends
  // to: a resumed run terminates the line a crash tore and goes on after it (DurableLog),
  // so a torn line can sit in the middle.
  kSkip,
};

// Calls fn(line, where) for each non-blank line of JSONL `text`, `where` being
// "source:line" for messages. The one JSONL line reader of the project.
void for_each_jsonl_line(
    std::string_view text, const std::string& source, MalformedLines policy,
    const std::function<void(nlohmann::json& line, const std::string& where)>& fn);

// Reads a predictions JSONL file: one {"item": "Category/name", "connections": [...]} per
// line, connections as [[i, j], ...] or [{"part1": i, "part2": j}, ...], and optionally
// "config": "label" to hold several methods in one file (docs/FORMATS.md, "Predictions").
// Other fields are ignored. Throws DataError naming the file, line and field on a
// malformed line (MalformedLines::kTornLastOnly). A later line for the same (config, item)
// replaces an earlier one, with a warning naming both lines. read_results reads these
// files into its offline lines through this function.
std::vector<RawPrediction> read_predictions(const std::filesystem::path& path);

// The same on text already in memory; `source` names it in errors.
std::vector<RawPrediction> parse_predictions(const std::string& text, const std::string& source);

}  // namespace rar

namespace rar {

// ---------------------------------------------------------------------------------------
// Repeated samples (run --samples N; docs/METRICS.md, "Repeated samples"): the reducers of
// an item's N answers, the one place that defines them.

// The majority vote of one item's samples: the edges predicted in more than half of them
// (strictly: in more than N/2 of the N samples given).
Prediction majority_vote(const std::vector<const Prediction*>& samples);

// A config's N samples scored on the same items, and what they reduce to.
struct SampledScores {
  std::string method;  // the config id
  int samples = 0;
  // per_sample[s]: sample s scored on every item (score_method: an item without a line for
  // sample s counts as an empty prediction, as for one sample).
  std::vector<Scoreboard> per_sample;
  // The headline, labelled `method`: every aggregate (overall, by category, by bucket) is
  // the mean over samples of per_sample's, so each macro figure is the mean over items of
  // the item's mean over samples; micro totals are summed over samples. Its `items` are
  // sample 0's (the per-item figures of every sample are in per_sample).
  Scoreboard mean;
  // "<method>+maj": each item's majority_vote, scored as one prediction.
  Scoreboard majority;
  // "<method>+best": each item's sample of highest F1 (the first on ties), an upper bound:
  // it picks with the ground truth.
  Scoreboard best;
  // The within-item standard deviation of F1: the square root of the mean over items of
  // each item's sample variance of F1 (divisor N - 1); 0 when N < 2.
  double within_item_sd_f1 = 0;
};

// per_sample[s]: sample s's predictions by item id (config_sample_predictions).
SampledScores score_samples(const std::string& method, const std::vector<const Item*>& items,
                            const std::vector<std::map<std::string, Prediction>>& per_sample);

// values[i][s]: `m`'s value on item i (per_sample's item order) for sample s.
std::vector<std::vector<double>> sample_values(const SampledScores& scores, const MetricSpec& m);
// The per-item means over samples of sample_values: what paired tests compare.
std::vector<double> item_means(const std::vector<std::vector<double>>& values);

}  // namespace rar
