// Reports people read: the paper's dataset statistics and results tables (Tables 1-7),
// rendered as Markdown, CSV or JSON, with bootstrap confidence intervals, paired tests
// between methods, PNG plots, one report.md, and a regression gate against a committed
// baseline. Everything is deterministic: the same inputs and seed give byte-identical files.
//
// Typical use (what `rar-eval report` does):
//   std::vector<Run> runs = read_all_runs({"results/"}, dataset);  // one Run per config
//   runs.push_back(predictor_run("complete", dataset, items));     // the floors
//   Report r = build_report(runs, n_floors, items, options);       // rescored, CIs, tests
//   write_report(r, "out/");                                        // md + csv + json + png
//   auto failures = check_baseline(r, read_baseline("base.json"), 0.01);
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"
#include "rar/predictors.hpp"

namespace rar {

// Version of every JSON/CSV document this module writes (docs/FORMATS.md). 2: table cells
// in JSON are numbers, {estimate, low, high} objects or null, no longer strings; documents
// of version 1 (the regression baseline) are still read.
inline constexpr int kReportFormatVersion = 2;

// One cell of a table: the text Markdown and CSV show (rounded), and the value JSON carries
// for it (unrounded), so that a reader of report.json never parses "0.645 [0.601, 0.690]".
struct TableCell {
  enum class Kind { kText, kCount, kNumber, kInterval, kNone };
  TableCell(std::string text) : text(std::move(text)) {}  // NOLINT: a label is the common cell
  TableCell(const char* text) : text(text) {}             // NOLINT
  static TableCell number(double value, std::string text);
  static TableCell count(long value);  // text: the decimal integer
  static TableCell interval(double estimate, double low, double high, std::string text);
  static TableCell none(std::string text = "-");  // no value: null in JSON

  std::string text;
  Kind kind = Kind::kText;
  double value = 0, low = 0, high = 0;  // kCount, kNumber: value; kInterval: all three
};
using TableRow = std::vector<TableCell>;

struct Table {
  std::string id;     // stable key, e.g. "main_results"; CSV rows carry it
  std::string title;  // heading shown to people
  std::vector<std::string> columns;
  std::vector<TableRow> rows;
  std::string note;  // optional line under the table
};

enum class TableFormat { kMarkdown, kCsv, kJson };
TableFormat parse_table_format(
    const std::string& s);  // "md", "csv", "json"; throws invalid_argument

std::string render_tables(const std::vector<Table>& tables, TableFormat format);

// Dataset statistics: totals (items, parts, connections with mean/std/min/max), per category,
// per part-count bucket, asset coverage.
std::vector<Table> dataset_tables(const Dataset& ds);
nlohmann::json dataset_stats_json(const Dataset& ds);

// Results tables shaped like the paper's: main results (F1, P, R, exact, + MCC), F1 by
// part count, F1 by category, error analysis (micro TP/FP/FN). `methods` are shown first,
// then `floors` (trivial predictors), in the order given.
std::vector<Table> results_tables(const std::vector<Scoreboard>& methods,
                                  const std::vector<Scoreboard>& floors);

// `rar-eval predictors sweep`: the geometric predictor's macro metrics at every fraction of
// geometric_sweep_fractions(), the best F1 and the default marked; skipped items noted.
Table geometric_sweep_table(const std::vector<const Item*>& items, const DistanceRun& run);

// `rar-eval predictors contacts`: the pairs where geometry and annotation disagree at
// `threshold` (of the diagonal), and the label swaps that reconcile them; with worst > 0,
// only the `worst` items of lowest geometric F1.
std::vector<Table> contact_tables(const std::vector<const Item*>& items, const DistanceRun& run,
                                  double threshold, int worst = 0);

// Every number of the scoreboards, per item too, with kReportFormatVersion.
nlohmann::json scoreboards_json(const std::vector<Scoreboard>& boards);

// ---------------------------------------------------------------------------------------
// Runs read back for reporting.

// One run configuration's predictions, validated against the dataset. Stored metrics are
// never trusted: a report rescores `predictions` against the ground truth.
//
// The items a run was run on are the keys of `predictions`: every item with a line for its
// config (ok or failed), or for a predictions file every item it names.
struct Run {
  std::string config;     // label shown in tables, plots and baselines
  std::string method;     // "method" field; the config label for a plain predictions file
  int k = 0;              // retrieved examples ("k"), 0 when not given
  std::string retrieval;  // "within" / "cross", empty when not given
  std::string source;     // the run it was read from: results dir name, else the file stem
  std::map<std::string, Prediction> predictions;  // by item id; failed items are empty
  std::vector<std::string> failed_items;          // status not ok (scored by scored_prediction)
  std::vector<std::string> unknown_items;         // not in the dataset: ignored
  // run --samples N > 1: samples[s] is sample s's predictions (samples[0] is
  // `predictions`); empty for a config with one sample. build_report scores such a run as
  // its mean over samples, and adds its "+maj" and "+best" rows (docs/METRICS.md).
  std::vector<std::map<std::string, Prediction>> samples;
};

// Reads the runs in `path`: a directory holding results.jsonl, or a .jsonl file (a run's
// results, or plain predictions named after the file's stem), through rar::read_results:
// one Run per config, each line scored by rar::scored_prediction (the run's tables and
// `score` score it alike). A line of a (config, item) counts by ResultsFile::add's rule.
// Bad lines throw DataError naming file, line and field.
// A path with no line at all (an empty results dir or file) is a DataError too, with
// empty_results_message(path), the words `view` uses for the same input.
std::vector<Run> read_runs(const std::filesystem::path& path, const Dataset& dataset);
std::string empty_results_message(const std::filesystem::path& path);

// The runs of several paths (`report --results A --results B ...`), in order. The configs of
// the first path keep their labels; every config of a later path is labelled by its run,
// "<config> [<source>]" (e.g. "zero-shot [runB]"), unless the label already is the source
// (a plain predictions file). A label still taken gets "[<path as given>]" instead, then
// " #<position of the path>", so no two runs share a label.
std::vector<Run> read_all_runs(const std::vector<std::filesystem::path>& paths,
                               const Dataset& dataset);

// The predictions of an offline predictor (rar::predict_items) on `items`, as a Run.
Run predictor_run(const std::string& name, const Dataset& dataset,
                  const std::vector<const Item*>& items, const PredictorOptions& options = {});

// ---------------------------------------------------------------------------------------
// Confidence intervals and paired tests (docs/METRICS.md, "Confidence intervals and
// paired tests").

struct Interval {
  double estimate = 0;  // the statistic on the items as given
  double low = 0, high = 0;
};

struct BootstrapOptions {
  int resamples = 10000;
  std::uint64_t seed = 1;
  double level = 0.95;  // two-sided coverage of every interval
};

// Percentile bootstrap interval of the mean of per-item `values`: items are resampled with
// replacement `resamples` times. The resampling indices depend only on (seed, size), so
// intervals of different metrics over the same items use the same resamples.
Interval bootstrap_mean(const std::vector<double>& values, const BootstrapOptions& options);

// The two-level percentile bootstrap of repeated samples (run --samples; docs/METRICS.md,
// "Repeated samples"): values[i] holds item i's samples. The estimate is the mean over items
// of each item's mean over its samples; each resample draws n items with replacement, then
// for each drawn item as many of its samples with replacement, and takes the same mean.
// Drawn from the same generator as bootstrap_mean, item index first, then that item's
// sample indices; with one sample per item it is bootstrap_mean's interval.
Interval bootstrap_two_level(const std::vector<std::vector<double>>& values,
                             const BootstrapOptions& options);

// A metric of metric_table() (rar/metrics.hpp), named by its key: the report iterates
// all_metrics(), so a new metric needs nothing here. The constants name the metrics the
// report refers to by name: F1 per group (paper Tables 3-4), F1 and exact in the retrieval
// table (Table 7), precision and recall in the plots.
struct Metric {
  std::string_view key;
  const MetricSpec& spec() const;  // throws std::out_of_range for a key not in the table
  friend auto operator<=>(const Metric&, const Metric&) = default;
  static const Metric kF1, kPrecision, kRecall, kExact, kMcc;
};
inline constexpr Metric Metric::kF1{"f1"};
inline constexpr Metric Metric::kPrecision{"precision"};
inline constexpr Metric Metric::kRecall{"recall"};
inline constexpr Metric Metric::kExact{"exact"};
inline constexpr Metric Metric::kMcc{"mcc"};

const std::vector<Metric>& all_metrics();           // metric_table() in table order
std::string metric_key(Metric m);                   // spec().key: "f1", "precision", ...
std::string metric_label(Metric m);                 // spec().label: "F1", "Prec.", ...
double metric_value(const ItemScore& s, Metric m);  // spec().item_value(s)
double metric_value(const Aggregate& a, Metric m);  // a.macro[key]: the macro mean
std::vector<double> metric_values(const std::vector<ItemScore>& scores, Metric m);

// Paired comparison of two methods on the same items: the mean difference a - b with its
// paired-bootstrap percentile interval, and a two-sided p-value from a paired sign-flip
// permutation test (random sign flips of the per-item differences; p = (1 + #{|mean| >=
// |observed|}) / (1 + resamples)).
struct PairedTest {
  std::string a, b;
  Metric metric = Metric::kF1;
  int items = 0;  // the items both methods have; 0: no common item, so no test (the rest unset)
  bool tested() const { return items > 0; }
  double mean_a = 0, mean_b = 0;
  Interval difference;  // mean of a - b
  double p_value = 1;
};
PairedTest paired_test(const std::vector<double>& a, const std::vector<double>& b,
                       const BootstrapOptions& options);  // sizes must match

// ---------------------------------------------------------------------------------------
// The report.

struct MethodReport {
  Scoreboard board;  // board.method is the config label; board.items: what it is scored on
  bool floor = false;
  std::string method;  // the Run's method, k, retrieval and source
  int k = 0;
  std::string retrieval, source;
  std::vector<std::string> failed_items;   // scored items whose status was not ok
  std::vector<std::string> missing_items;  // ItemSet::kUnion: items it has no line for
  std::map<Metric, Interval> overall;      // macro figures with intervals
  std::map<std::string, Interval> f1_by_bucket, f1_by_category;
  std::string paper_key;  // key of data/paper_results.json main_results, or empty
  // Repeated samples (Run::samples): how many (1 without), the within-item standard
  // deviation of F1, and each paired metric's per-item mean over samples (by metric key,
  // then item id), which the paired tests compare. `overall` and the per-group intervals
  // are then two-level (bootstrap_two_level), `board` the mean over samples.
  int samples = 1;
  double within_item_sd_f1 = 0;
  std::map<std::string, std::map<std::string, double>> item_means;
  // "majority" or "best" for the rows a sampled run adds ("<config>+maj", "<config>+best"),
  // "" otherwise.
  std::string sample_reducer;
};

// Which items each method is scored on (`report --item-set`).
enum class ItemSet {
  kOwn,           // each method on the items it was run on (default)
  kIntersection,  // every method on the items all runs have
  kUnion,         // every method on all the report's items; those it lacks count as empty
};
ItemSet parse_item_set(const std::string& s);  // "own", "intersection", "union"; throws
                                               // invalid_argument
std::string item_set_name(ItemSet s);

struct ReportOptions {
  BootstrapOptions bootstrap;
  ItemSet item_set = ItemSet::kOwn;
  nlohmann::json paper;  // data/paper_results.json, or null to leave the paper out
  std::string title = "rar-eval report";
};

struct Report {
  std::string title;
  ItemSet item_set = ItemSet::kOwn;
  int items = 0;  // the report's items: those given, or for kIntersection those common to all
  std::map<std::string, int> items_by_bucket, items_by_category;  // the report's items
  std::vector<MethodReport> methods;  // runs in the order given, then floors
  std::vector<PairedTest> paired;     // the paired metrics (F1, exact, MCC) for every pair,
                                      // on its common items
  std::vector<Table> tables;          // what report.md shows, in order
  BootstrapOptions bootstrap;
  nlohmann::json paper;
  // The tree task's figures (rar::add_report_tree_tables of rar/tree.hpp: its tables are in
  // `tables` too), under "trees" of report.json; null when no run has tree configs.
  nlohmann::json trees;
};

// Scores every run on its items among `items` as options.item_set says (kOwn: the items it
// has; kIntersection: the items every run has; kUnion: all of `items`, the ones it lacks
// scored as empty predictions and listed as missing) and computes the intervals, the paired
// tests (each pair on the items both have) and the tables. The last `floors` runs are the
// floors. Throws DataError when a run has none of the items it would be scored on (or, for
// kIntersection, when no item is common to all runs).
Report build_report(const std::vector<Run>& runs, std::size_t floors,
                    const std::vector<const Item*>& items, const ReportOptions& options);

// What `rar-eval report` scores, gathered from its flags: every path of `results` read
// (read_all_runs); with `items_flag`, a run that has no line for any of them is left out
// with a warning. The report's items: `items_flag`, else those any run covers, in dataset
// order (all without runs); for ItemSet::kIntersection only those every run has. A warning
// per run with items that did not end ok or that covers fewer items. Then the `floors`
// (offline predictors; "none" is skipped, one already a run is not repeated), predicted
// on those items with the work dir's cache. Throws std::invalid_argument naming an unknown
// floor, DataError when nothing is left to report.
struct ReportInputs {
  std::vector<Run> runs;  // the runs, then the floors
  std::size_t floors = 0;
  std::vector<const Item*> items;
};
ReportInputs gather_report_inputs(const Dataset& dataset,
                                  const std::vector<std::filesystem::path>& results,
                                  const std::string& items_flag, ItemSet item_set,
                                  const std::vector<std::string>& floors,
                                  const std::filesystem::path& work_dir);

// The paper's published figures for report and view: the file `flag`, null for "none",
// or by default data/paper_results.json here or in the source tree this binary was built
// from (null with a warning when absent). DataError for a missing or malformed file.
nlohmann::json load_paper_figures(const std::string& flag);

// Every number of the report (per method, per item, intervals, paired tests, the paper's
// figures) with kReportFormatVersion.
nlohmann::json report_json(const Report& r);
// Every figure with its interval in long form: table,row,column,value,low,high.
std::string report_numbers_csv(const Report& r);

// PNG plots of the report (cairo), written into `dir`: F1 by part count with intervals,
// F1 by category, precision against recall, and the k ablation when k varies. Returns
// (file name, caption) pairs in the order report.md shows them.
std::vector<std::pair<std::string, std::string>> write_plots(const Report& r,
                                                             const std::filesystem::path& dir);

// Writes report.md (tables and plots, linked relatively), report.csv (the tables),
// numbers.csv, report.json and the plots into `dir`.
void write_report(const Report& r, const std::filesystem::path& dir);

// ---------------------------------------------------------------------------------------
// Regression gate.

// One figure of a table: e.g. ("main_results", "complete", "F1", 0.645).
struct BaselineCell {
  std::string table, row, column;
  double value = 0;
};
struct Baseline {
  int items = 0;
  std::vector<BaselineCell> cells;
};

// The gated figures of a report: main_results (every metric_table() metric, by key) and
// F1 by part count and by category, for every method.
Baseline baseline_of(const Report& r);
nlohmann::json baseline_json(const Baseline& b);
// Throws DataError naming the file and field of a malformed baseline.
Baseline read_baseline(const std::filesystem::path& path);

// A baseline cell the report fell below by more than the allowed drop (or, for a metric
// whose lower is better, rose above by more), or could not find.
struct GateFailure {
  BaselineCell cell;
  bool missing = false;  // the report has no such cell
  double value = 0;      // the report's figure
  double max_drop = 0;
  bool higher_is_better = true;  // the cell's metric (MetricSpec::higher_is_better)
  std::string message() const;   // names table, method, metric, value, baseline, allowed drop
};
// Compares every baseline cell with the report: a main_results cell in the direction of its
// metric's higher_is_better, the per-group F1 cells as higher-is-better. The cells of a
// deterministic predictor (a floor, or a run's offline predictor: predictor_names()) may
// move by at most max_drop either way. An item-count mismatch is a failure too.
std::vector<GateFailure> check_baseline(const Report& r, const Baseline& baseline, double max_drop);
// `report --baseline FILE`: check_baseline against the file, each failure logged as an
// error naming its cell and a summary line either way. Returns whether the gate passed.
bool gate_passes(const Report& r, const std::filesystem::path& baseline_file, double max_drop);

// The "samples" table of a run's tables and of a report (docs/METRICS.md, "Repeated
// samples"): per config of more than one sample, N, the mean F1 over samples with its
// two-level interval, the within-item standard deviation of F1, the majority vote's F1 and
// best-of-N's F1 (an upper bound). None when no config has more than one sample.
struct SampleRow {
  std::string config;
  int samples = 1;
  Interval mean_f1;
  double within_item_sd_f1 = 0;
  double majority_f1 = 0, best_f1 = 0;
};
std::optional<Table> samples_table(const std::vector<SampleRow>& rows);
// The row of `scores` (its F1 interval by bootstrap_two_level with `options`).
SampleRow sample_row(const SampledScores& scores, const BootstrapOptions& options);

// Fixed-precision formatting used by every table.
std::string fmt3(double x);                                // 0.537
std::string percent1(double x);                            // 0.088 -> "8.8%"
std::string format_metric(const MetricSpec& m, double x);  // percent1 when m.percent, else fmt3
TableCell metric_cell(const MetricSpec& m, double x);      // format_metric's text, x unrounded
TableCell share_cell(long x, long of);  // x / of as percent1, or none when of is 0

}  // namespace rar
