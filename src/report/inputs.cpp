// gather_report_inputs and load_paper_figures: what `rar-eval report` (and the viewer)
// score, from the flags that name it.
#include <fmt/format.h>

#include <algorithm>
#include <set>
#include <stdexcept>

#include "rar/log.hpp"
#include "rar/report.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

// The runs of `results`; with --items, a run that has none of them is left out.
std::vector<Run> runs_with_items(const Dataset& ds,
                                 const std::vector<std::filesystem::path>& results,
                                 const std::string& items_flag) {
  std::set<std::string> selected;
  if (!items_flag.empty())
    for (const Item* it : ds.select(items_flag)) selected.insert(it->id());
  std::vector<Run> runs;
  for (auto& run : read_all_runs(results, ds)) {
    if (!items_flag.empty() &&
        std::none_of(run.predictions.begin(), run.predictions.end(),
                     [&](const auto& p) { return selected.count(p.first) > 0; })) {
      rar::log::warn("{}: no line for any of --items {}; left out of the report", run.config,
                     items_flag);
      continue;
    }
    runs.push_back(std::move(run));
  }
  if (!results.empty() && !items_flag.empty() && runs.empty())
    throw DataError("no run has a line for any of --items " + items_flag);
  return runs;
}

// The report's items: --items, else those any run covers, in dataset order; for
// --item-set intersection only those every run has (the floors are predicted on these).
std::vector<const Item*> report_items(const Dataset& ds, const std::vector<Run>& runs,
                                      const std::string& flag, ItemSet set) {
  std::vector<const Item*> items;
  if (!flag.empty() || runs.empty()) {
    items = ds.select(flag);
  } else {
    for (const auto& it : ds.items())
      if (std::any_of(runs.begin(), runs.end(),
                      [&](const Run& run) { return run.predictions.count(it.id()) > 0; }))
        items.push_back(&it);
  }
  if (set != ItemSet::kIntersection || runs.empty()) return items;
  std::vector<const Item*> common;
  for (const Item* it : items)
    if (std::all_of(runs.begin(), runs.end(),
                    [&](const Run& r) { return r.predictions.count(it->id()) > 0; }))
      common.push_back(it);
  if (common.empty())
    throw DataError(
        fmt::format("--item-set intersection: no item of the report's {} is common to all {} runs "
                    "(--item-set own scores each run on its own items)",
                    items.size(), runs.size()));
  return common;
}

// What a reader should know of each run's coverage before reading the tables.
void warn_coverage(const std::vector<Run>& runs, const std::vector<const Item*>& items,
                   ItemSet set) {
  std::set<std::string> in_report;
  for (const Item* it : items) in_report.insert(it->id());
  for (const auto& run : runs) {
    std::size_t own = 0, failed = 0;
    for (const Item* it : items) own += run.predictions.count(it->id());
    for (const auto& f : run.failed_items) failed += in_report.count(f);
    if (failed > 0)
      rar::log::warn(
          "{}: {} items did not end ok (truncated answers scored on their complete "
          "entries, the others as empty; docs/FORMATS.md, \"Statuses\")",
          run.config, failed);
    if (own < items.size())
      rar::log::info("{}: {} of the report's {} items{}", run.config, own, items.size(),
                     set == ItemSet::kUnion ? "; the others are scored as empty (missing)"
                                            : "; scored on those");
  }
}

}  // namespace

ReportInputs gather_report_inputs(const Dataset& ds,
                                  const std::vector<std::filesystem::path>& results,
                                  const std::string& items_flag, ItemSet item_set,
                                  const std::vector<std::string>& floors,
                                  const std::filesystem::path& work_dir) {
  for (const auto& name : floors)
    if (name != "none" && !is_predictor(name))
      throw std::invalid_argument("unknown predictor '" + name + "'");
  ReportInputs in;
  in.runs = runs_with_items(ds, results, items_flag);
  in.items = report_items(ds, in.runs, items_flag, item_set);
  if (in.items.empty()) throw DataError("the runs cover no item of the dataset");
  warn_coverage(in.runs, in.items, item_set);
  for (const auto& name : floors) {
    if (name == "none") continue;
    if (std::any_of(in.runs.begin(), in.runs.end(),
                    [&](const Run& r) { return r.config == name; })) {
      rar::log::info("floor '{}' is already a run; not repeated", name);
      continue;
    }
    PredictorOptions po;
    po.cache_dir = work_dir;  // the cache `run` and `predictors` fill
    in.runs.push_back(predictor_run(name, ds, in.items, po));
    ++in.floors;
  }
  return in;
}

nlohmann::json load_paper_figures(const std::string& flag) {
  if (flag == "none") return nullptr;
  std::vector<std::filesystem::path> candidates;
  if (!flag.empty()) {
    candidates.push_back(flag);
  } else {
    candidates.push_back("data/paper_results.json");
#ifdef RAR_SOURCE_DIR
    candidates.push_back(std::filesystem::path(RAR_SOURCE_DIR) / "data/paper_results.json");
#endif
  }
  for (const auto& p : candidates) {
    if (!std::filesystem::exists(p)) continue;
    auto j = nlohmann::json::parse(read_file(p), nullptr, false);
    if (j.is_discarded()) throw DataError(p.string() + ": malformed JSON");
    return j;
  }
  if (!flag.empty()) throw DataError(flag + ": no such file (--paper)");
  rar::log::warn("data/paper_results.json not found; the report leaves the paper out");
  return nullptr;
}

}  // namespace rar
