// Reading runs back for reporting: runner results.jsonl or plain predictions JSONL, through
// read_results, grouped by config. It never trusts stored metrics (the report rescores the
// entries by scored_prediction).
#include <fmt/format.h>

#include <set>

#include "rar/log.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"

namespace rar {
using nlohmann::json;

namespace {

// A run's results or a plain predictions file, through the one reader and the one scoring
// rule (rar/results.hpp): per (config, item) the line that counts and what it is scored as
// are those of the run's own tables and of `score`.
std::vector<Run> read_runs_file(const std::filesystem::path& file, const Dataset& ds,
                                bool& any_lines) {
  const std::string source = run_dir_name(file);
  const ResultsFile results = read_results(file, source);
  any_lines = !results.lines.empty();
  std::vector<Run> runs;
  for (const std::string& config : results.configs) {
    // A tree config's lines are scored by the tree table (rar::add_report_tree_tables).
    bool tree = false;
    for (const auto& [key, line] : results.lines)
      if (key.first == config) {
        tree = line.is_tree();
        break;
      }
    if (tree) continue;
    Run run{config, config, 0, "", source};
    for (const auto& [key, line] : results.lines) {
      if (key.first != config) continue;
      run.method = line.method, run.k = line.k, run.retrieval = line.retrieval;
      const Item* item = ds.find(line.item);
      if (!item) {
        run.unknown_items.push_back(line.item);
        continue;
      }
      run.predictions[line.item] = scored_prediction(line, *item);
      if (line.status != Status::kOk) run.failed_items.push_back(line.item);
    }
    if (const int n = results.samples(config); n > 1) {
      run.samples.resize(static_cast<std::size_t>(n));
      run.samples[0] = run.predictions;
      for (const auto& [key, line] : results.sample_lines) {
        if (std::get<0>(key) != config) continue;
        if (const Item* item = ds.find(line.item))
          run.samples[static_cast<std::size_t>(line.sample)][line.item] =
              scored_prediction(line, *item);
      }
    }
    if (!run.unknown_items.empty())
      rar::log::warn("{}: {}: {} items not in the dataset ignored (first: {})", file.string(),
                     run.config, run.unknown_items.size(), run.unknown_items.front());
    runs.push_back(std::move(run));
  }
  return runs;
}

}  // namespace

std::vector<Run> read_runs(const std::filesystem::path& path, const Dataset& dataset) {
  namespace fs = std::filesystem;
  const bool dir = fs::is_directory(path);
  const fs::path file = dir ? path / "results.jsonl" : path;
  if (dir && !fs::exists(file))
    throw DataError(fmt::format("{}: no results.jsonl in this directory", path.string()));
  if (!fs::exists(path))
    throw DataError(fmt::format("{}: no such file or directory", path.string()));
  bool any_lines = false;
  std::vector<Run> runs = read_runs_file(file, dataset, any_lines);
  // A report of nothing but the floors is not what was asked for (and `view` refuses the
  // same input): an empty run is an error that says so. A run of the tree task alone has
  // no connection runs: its tree tables are the report.
  if (runs.empty() && !any_lines) throw DataError(empty_results_message(path));
  return runs;
}

std::string empty_results_message(const std::filesystem::path& path) {
  return fmt::format(
      "{}: no item lines: the results {} is empty (nothing has been run into it yet, or no "
      "line of it could be read)",
      path.string(), std::filesystem::is_directory(path) ? "dir" : "file");
}

std::vector<Run> read_all_runs(const std::vector<std::filesystem::path>& paths,
                               const Dataset& dataset) {
  std::vector<Run> runs;
  std::set<std::string> labels;
  for (std::size_t i = 0; i < paths.size(); ++i)
    for (auto& run : read_runs(paths[i], dataset)) {
      const std::string config = run.config;
      if (i > 0 && config != run.source) run.config = fmt::format("{} [{}]", config, run.source);
      if (labels.count(run.config)) run.config = fmt::format("{} [{}]", config, paths[i].string());
      if (labels.count(run.config)) run.config += fmt::format(" #{}", i + 1);
      labels.insert(run.config);
      runs.push_back(std::move(run));
    }
  return runs;
}

Run predictor_run(const std::string& name, const Dataset& dataset,
                  const std::vector<const Item*>& items, const PredictorOptions& options) {
  Run run{name, name};
  run.source = name;
  PredictorRun p = predict_items(name, items, dataset, options);
  run.predictions = std::move(p.predictions);
  for (const auto& [item, why] : p.skipped) run.failed_items.push_back(item);
  return run;
}

}  // namespace rar
