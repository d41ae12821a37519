// rar-eval score: score prediction files (and the trivial floors) against the ground truth.
#include <fmt/format.h>

#include <iostream>
#include <nlohmann/json.hpp>
#include <set>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/metrics.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar::cli {
namespace {

struct ScoreOptions {
  std::vector<std::string> predictions;  // [NAME=]FILE
  std::string items = "all";
  std::string floors = "complete,chain,star";
  std::string format = "md";
  std::filesystem::path out;
};

// One method per config of a run's results (NAME:config when it has several) or of a
// plain predictions file, read and scored by the one rule (rar/results.hpp), so that a
// line counts here as in the run's tables and the report.
std::vector<Scoreboard> score_file(const std::string& spec, const Dataset& ds,
                                   const std::vector<const Item*>& items,
                                   std::vector<TreeRow>& trees) {
  auto eq = spec.find('=');
  std::filesystem::path file = eq == std::string::npos ? spec : spec.substr(eq + 1);
  if (!std::filesystem::exists(file))
    throw DataError(file.string() + ": no such predictions or results file");
  const ResultsFile results = read_results(file, eq == std::string::npos ? "" : spec.substr(0, eq));
  // A run is named after its directory (given as DIR, DIR/, DIR/results.jsonl or "."),
  // any other file after its stem.
  std::string name = spec.substr(0, eq == std::string::npos ? 0 : eq);
  if (name.empty()) name = run_dir_name(file);
  std::vector<Scoreboard> out;
  for (const std::string& config : results.configs) {
    if (is_tree_config(results, config)) {  // scored by the tree table
      for (TreeRow& row : run_tree_rows(results, {config}, items)) {
        row.label = results.configs.size() == 1 ? name : name + ":" + config;
        trees.push_back(std::move(row));
      }
      continue;
    }
    const std::string label = results.plain_predictions     ? config
                              : results.configs.size() == 1 ? name
                                                            : name + ":" + config;
    Scoreboard b = score_method(label, items, config_predictions(results, config, items));
    if (!b.missing_items.empty())
      rar::log::warn("{}: {}: {} items have no prediction and are scored as empty", file.string(),
                     label, b.missing_items.size());
    out.push_back(std::move(b));
  }
  if (out.empty() && results.plain_predictions) {  // an empty predictions file: all missing
    out.push_back(score_method(name, items, {}));
    rar::log::warn("{}: {}: {} items have no prediction and are scored as empty", file.string(),
                   name, out.back().missing_items.size());
  } else if (out.empty() && trees.empty()) {
    rar::log::warn("{}: a results file with no item lines", file.string());
  }
  std::set<std::string> unknown;
  for (const auto& [key, line] : results.lines)
    if (!ds.find(line.item) && unknown.insert(line.item).second)
      rar::log::warn("{}: item '{}' is not in the dataset; ignored", line.where, line.item);
  return out;
}

void run_score(const GlobalOptions& g, const ScoreOptions& o) {
  TableFormat format = parse_table_format(o.format);
  Dataset ds = Dataset::load(data_dir(g));
  auto items = ds.select(o.items);
  std::vector<Scoreboard> methods, floors;
  std::vector<TreeRow> trees;
  for (const auto& spec : o.predictions)
    for (Scoreboard& b : score_file(spec, ds, items, trees)) methods.push_back(std::move(b));
  for (const auto& name : split_list(o.floors)) {
    if (name == "none") continue;
    if (!is_predictor(name))
      throw CLI::ValidationError("--floors", "unknown predictor '" + name + "'");
    PredictorOptions po;
    po.cache_dir = g.work;  // the cache `run` and `predictors` fill
    floors.push_back(score_method(name, items, predict_items(name, items, ds, po).predictions));
  }
  // A file of tree configs alone has no connection tables.
  auto tables = methods.empty() && floors.empty() && !trees.empty()
                    ? std::vector<Table>{}
                    : results_tables(methods, floors);
  std::vector<Scoreboard> all = methods;
  all.insert(all.end(), floors.begin(), floors.end());
  nlohmann::json scores = scoreboards_json(all);
  if (!trees.empty()) {  // the tree task's configs, beside the tree floors
    add_tree_floor_rows(trees, items);
    score_tree_rows(trees, items, {});
    for (Table& t : tree_tables(trees, BootstrapOptions{})) tables.push_back(std::move(t));
    scores["trees"] = tree_report_json(trees, BootstrapOptions{});
  }
  if (!o.out.empty()) {
    write_file_atomic(o.out / "tables.md", render_tables(tables, TableFormat::kMarkdown));
    write_file_atomic(o.out / "tables.csv", render_tables(tables, TableFormat::kCsv));
    write_file_atomic(o.out / "scores.json", scores.dump(2) + "\n");
    rar::log::info("wrote {}/tables.md, tables.csv, scores.json", o.out.string());
  }
  if (format == TableFormat::kJson)
    std::cout << scores.dump(2) << "\n";
  else
    std::cout << render_tables(tables, format);
}

}  // namespace

void add_score_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<ScoreOptions>();
  auto* cmd = app.add_subcommand(
      "score",
      "Score predictions against the ground truth with the paper's metrics (macro P/R/F1, exact "
      "match) plus MCC, by part count, by category and error analysis, beside the trivial floors.\n"
      "A predictions file is JSONL: {\"item\": \"Category/name\", \"connections\": [[i, j], ...]} "
      "per line ({\"part1\": i, \"part2\": j} objects are accepted too). A run's results.jsonl "
      "(or its directory) is read as the run's tables read it, one method per config "
      "(NAME:config when it has several). Items without a line score as empty predictions.");
  cmd->add_option("-p,--predictions", o->predictions,
                  "Predictions JSONL or a run's results (file or dir), as FILE or NAME=FILE "
                  "(repeatable); none = floors only")
      ->type_name("[NAME=]FILE");
  cmd->add_option("--items", o->items, "Comma-separated Category/name ids or categories, or all")
      ->capture_default_str();
  cmd->add_option("--floors", o->floors, "Trivial predictors to score beside (or none)")
      ->capture_default_str();
  cmd->add_option("--format", o->format, "md, csv or json")
      ->check(CLI::IsMember({"md", "csv", "json"}))
      ->capture_default_str();
  cmd->add_option("--out", o->out, "Also write tables.md, tables.csv and scores.json here")
      ->type_name("DIR");
  cmd->callback([&g, o] { run_score(g, *o); });
}

}  // namespace rar::cli
