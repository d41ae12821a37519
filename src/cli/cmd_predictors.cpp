// rar-eval predictors sweep|contacts|score: the mesh-based predictors on their own — the
// geometric threshold curve, the pairs where geometry and annotation disagree, and the
// offline predictors' scores with the work-dir cache.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/metrics.hpp"
#include "rar/plugin.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"

namespace rar::cli {
namespace {

struct PredictorsOptions {
  std::string items = "all";
  std::string format = "md";
  bool no_cache = false;
  // contacts
  double threshold = kGeometricThreshold;
  int worst = 0;
  bool skip_missing = false;
  // score
  std::string methods = "geometric,shape-prior,complete,chain,star";
};

ContactOptions contact_options(const GlobalOptions& g, const PredictorsOptions& o) {
  ContactOptions c;
  if (!o.no_cache) c.cache_dir = g.work;
  return c;
}

// Distances for every item; an item whose meshes cannot be read is reported and gets no
// contact at all (scored as an empty prediction), so the other items still count.
std::vector<PairDistances> all_distances(const std::vector<const Item*>& items,
                                         const ContactOptions& c) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<PairDistances> out;
  int failed = 0;
  for (std::size_t k = 0; k < items.size(); ++k) {
    const Item& item = *items[k];
    try {
      out.push_back(compute_pair_distances(item, c));
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: every item would fail alike
    } catch (const std::exception& e) {
      spdlog::error("{}", e.what());
      ++failed;
      PairDistances none;
      none.item = item.id();
      none.parts_ct = item.parts_ct;
      none.distance.assign(static_cast<std::size_t>(item.parts_ct) * item.parts_ct,
                           PairDistances::kFar);
      out.push_back(std::move(none));
    }
    spdlog::debug("[{}/{}] {}", k + 1, items.size(), item.id());
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  spdlog::info("pair distances of {} items in {:.1f} s ({}){}", items.size(), secs,
               c.cache_dir.empty() ? "no cache" : "cache " + c.cache_dir.string(),
               failed ? fmt::format(", {} items failed", failed) : "");
  return out;
}

void print(const std::vector<Table>& tables, const std::string& format) {
  std::cout << render_tables(tables, parse_table_format(format));
}

void run_sweep(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  const auto items = ds.select(o.items);
  const auto distances = all_distances(items, contact_options(g, o));
  const auto curve = sweep_thresholds(items, distances, geometric_sweep_fractions());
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
    std::vector<std::string> row{fmt::format("{:g}", curve[k].fraction)};
    for (const MetricSpec& m : metric_table()) row.push_back(format_metric(m, a.macro.at(m.key)));
    row.insert(row.end(), {std::to_string(a.tp), std::to_string(a.fp), std::to_string(a.fn), mark});
    t.rows.push_back(std::move(row));
  }
  double diag_sum = 0;
  for (const auto& d : distances) diag_sum += d.diagonal;
  t.note = fmt::format(
      "Threshold: surface distance as a fraction of the item's bounding-box diagonal (mean "
      "diagonal {:.3f} m over {} items). Macro averages over items. The geometric predictor "
      "sees the assembled poses: a dataset reference, not a rival to the VLM methods.",
      diag_sum / std::max<std::size_t>(1, distances.size()), items.size());
  print({t}, o.format);
}

void run_contacts(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  auto items = ds.select(o.items);
  if (o.skip_missing)
    std::erase_if(items, [](const Item* item) { return !item->assets.missing_parts.empty(); });
  const auto distances = all_distances(items, contact_options(g, o));
  std::vector<std::size_t> order(items.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::vector<ItemScore> scores;
  for (std::size_t k = 0; k < items.size(); ++k)
    scores.push_back(score_item(*items[k], contacts_within(distances[k], o.threshold)));
  if (o.worst > 0) {
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return scores[a].f1 < scores[b].f1; });
    order.resize(std::min<std::size_t>(order.size(), o.worst));
  }
  Table t;
  t.id = "contact_disagreements";
  t.title = fmt::format("Geometry vs annotation at threshold {:g} of the diagonal", o.threshold);
  t.columns = {"Item", "F1", "Pair", "Kind", "Distance (mm*)", "Fraction"};
  for (std::size_t k : order) {
    const Item& item = *items[k];
    const PairDistances& d = distances[k];
    for (const auto& c : contact_disagreements(item, d, o.threshold)) {
      const bool missing =
          std::count(d.missing_parts.begin(), d.missing_parts.end(), c.pair.first) ||
          std::count(d.missing_parts.begin(), d.missing_parts.end(), c.pair.second);
      const std::string kind =
          c.in_truth ? (missing ? "truth, part has no mesh" : "truth, far") : "close, not truth";
      const bool far = !std::isfinite(c.fraction);
      t.rows.push_back({item.id(), fmt3(scores[k].f1),
                        fmt::format("{}-{}", c.pair.first, c.pair.second), kind,
                        far ? fmt::format("> {:.1f}", d.cap * 1000)
                            : fmt::format("{:.1f}", c.fraction * d.diagonal * 1000),
                        far ? fmt::format("> {:g}", ContactOptions{}.cap_fraction)
                            : fmt::format("{:.4f}", c.fraction)});
    }
  }
  t.note =
      "truth, far: an annotated connection whose parts do not come within the threshold "
      "(hidden fastener, annotation error or missing mesh). close, not truth: parts that "
      "touch but are not annotated as connected. * mesh units x 1000: millimetres if the "
      "meshes are in metres, as the dataset README says (docs/METRICS.md doubts it).";
  Table swaps;
  swaps.id = "label_swaps";
  swaps.title = "Part-id swaps in the annotation that reconcile it with the geometry";
  swaps.columns = {"Item", "Swap", "F1 before", "F1 after"};
  for (std::size_t k : order)
    for (const auto& s : label_swaps(*items[k], distances[k], o.threshold))
      swaps.rows.push_back({items[k]->id(), fmt::format("{} <-> {}", s.a, s.b), fmt3(s.f1_before),
                            fmt3(s.f1_after)});
  swaps.note =
      "Greedy: the best single swap first, at most 3, each raising the item's geometric F1 by "
      ">= 0.05. Evidence that two part labels (or mesh files) are swapped.";
  print({t, swaps}, o.format);
}

void run_score(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  const auto items = ds.select(o.items);
  std::vector<Scoreboard> boards;
  for (const auto& name : split_list(o.methods)) {
    if (!is_predictor(name))
      throw CLI::ValidationError("--methods", "unknown predictor '" + name + "'");
    PredictorOptions po;
    if (!o.no_cache) po.cache_dir = g.work;
    const auto start = std::chrono::steady_clock::now();
    const PredictorRun run = predict_items(name, items, ds, po);
    spdlog::info("{}: {} items in {:.1f} s", name, items.size(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    boards.push_back(score_method(name, items, run.predictions));
  }
  if (o.format == "json")
    std::cout << scoreboards_json(boards).dump(2) << "\n";
  else
    print(results_tables({}, boards), o.format);
}

}  // namespace

void add_predictors_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<PredictorsOptions>();
  auto* cmd = app.add_subcommand(
      "predictors",
      "Offline predictors (no model): the geometric contact predictor's threshold sweep, the "
      "pairs where mesh contacts and annotation disagree, and the offline predictors' scores. "
      "Pair distances and shape features are cached under --work, keyed by mesh content.");
  cmd->require_subcommand(1);
  auto common = [&](CLI::App* sub) {
    sub->add_option("--items", o->items, "Comma-separated Category/name ids or categories, or all")
        ->capture_default_str();
    sub->add_option("--format", o->format, "md, csv or json")
        ->check(CLI::IsMember({"md", "csv", "json"}))
        ->capture_default_str();
    sub->add_flag("--no-cache", o->no_cache, "Recompute everything; read and write no cache");
  };
  auto* sweep = cmd->add_subcommand(
      "sweep", "Macro P/R/F1/MCC of the geometric predictor at each threshold of the sweep");
  common(sweep);
  sweep->callback([&g, o] { run_sweep(g, *o); });

  auto* contacts = cmd->add_subcommand(
      "contacts",
      "Ground-truth pairs whose parts are far apart and close pairs that are not ground truth "
      "(candidates for annotation errors or hidden fasteners)");
  common(contacts);
  contacts->add_option("--threshold", o->threshold, "Fraction of the item diagonal")
      ->check(CLI::Range(0.0, ContactOptions{}.cap_fraction))
      ->capture_default_str();
  contacts->add_option("--worst", o->worst, "Only the N items with the lowest geometric F1")
      ->check(CLI::NonNegativeNumber);
  contacts->add_flag("--skip-missing", o->skip_missing,
                     "Leave out the items with a missing mesh (their far pairs are no finding)");
  contacts->callback([&g, o] { run_contacts(g, *o); });

  auto* score = cmd->add_subcommand("score", "Score offline predictors (paper-style tables)");
  common(score);
  score->add_option("--methods", o->methods, "Comma-separated predictor names")
      ->capture_default_str();
  score->callback([&g, o] { run_score(g, *o); });
}

}  // namespace rar::cli
