// rar-eval predictors sweep|contacts|score: the mesh-based predictors on their own — the
// geometric threshold curve, the pairs where geometry and annotation disagree, and the
// offline predictors' scores with the work-dir cache.
#include <fmt/format.h>

#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/metrics.hpp"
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

void print(const std::vector<Table>& tables, const std::string& format) {
  std::cout << render_tables(tables, parse_table_format(format));
}

void run_sweep(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  const auto items = ds.select(o.items);
  print({geometric_sweep_table(items, measure_items(items, contact_options(g, o)))}, o.format);
}

void run_contacts(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  auto items = ds.select(o.items);
  if (o.skip_missing)
    std::erase_if(items, [](const Item* item) { return !item->assets.missing_parts.empty(); });
  print(contact_tables(items, measure_items(items, contact_options(g, o)), o.threshold, o.worst),
        o.format);
}

void run_score(const GlobalOptions& g, const PredictorsOptions& o) {
  const Dataset ds = Dataset::load(data_dir(g));
  PredictorOptions po;
  if (!o.no_cache) po.cache_dir = g.work;
  std::vector<Scoreboard> boards;
  try {
    boards = score_predictors(split_list(o.methods), ds.select(o.items), ds, po);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError("--methods", e.what());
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
