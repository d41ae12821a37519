// rar-eval report: turn runs into the report a researcher reads (tables beside the paper,
// intervals, paired tests, plots) and, for CI, gate them against a committed baseline.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iostream>
#include <set>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"

namespace rar::cli {
namespace {

struct ReportCliOptions {
  std::vector<std::filesystem::path> results;
  std::string items;             // empty: the items the runs cover (all when there are none)
  std::string item_set = "own";  // which of them each method is scored on
  std::string floors = "complete,chain,star";
  std::filesystem::path out = "rar-report";
  int resamples = 10000;
  std::uint64_t seed = 1;
  std::string paper;  // empty: data/paper_results.json; "none": leave the paper out
  std::string title = "rar-eval report";
  std::filesystem::path baseline, write_baseline;
  double max_drop = 0.01;
  bool html = false;  // also the viewer's site in <out>/site
};

// The items of the report: --items, else those any run covers, in dataset order; for
// --item-set intersection only those every run has (the floors are predicted on these).
std::vector<const Item*> report_items(const Dataset& ds, const std::vector<Run>& runs,
                                      const std::string& flag, ItemSet set) {
  std::vector<const Item*> items;
  if (!flag.empty() || runs.empty()) {
    items = ds.select(flag);
  } else {
    for (const auto& it : ds.items())
      for (const auto& run : runs)
        if (run.predictions.count(it.id())) {
          items.push_back(&it);
          break;
        }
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

void run_report(const GlobalOptions& g, const ReportCliOptions& o) {
  if (o.resamples < 1) throw CLI::ValidationError("--resamples", "must be at least 1");
  const ItemSet item_set = parse_item_set(o.item_set);  // the flag's check admits only these
  Dataset ds = Dataset::load(data_dir(g));
  std::vector<Run> runs;
  std::set<std::string> selected;  // --items
  if (!o.items.empty())
    for (const Item* it : ds.select(o.items)) selected.insert(it->id());
  for (auto& run : read_all_runs(o.results, ds)) {
    // With --items, a run may have none of them: say so and leave it out.
    if (!o.items.empty()) {
      if (std::none_of(run.predictions.begin(), run.predictions.end(),
                       [&](const auto& p) { return selected.count(p.first) > 0; })) {
        spdlog::warn("{}: no line for any of --items {}; left out of the report", run.config,
                     o.items);
        continue;
      }
    }
    runs.push_back(std::move(run));
  }
  if (!o.results.empty() && !o.items.empty() && runs.empty())
    throw DataError("no run has a line for any of --items " + o.items);
  auto items = report_items(ds, runs, o.items, item_set);
  if (items.empty()) throw DataError("the runs cover no item of the dataset");
  for (const auto& run : runs) {
    std::set<std::string> in_report;
    for (const Item* it : items) in_report.insert(it->id());
    std::size_t own = 0, failed = 0;
    for (const Item* it : items) own += run.predictions.count(it->id());
    for (const auto& f : run.failed_items) failed += in_report.count(f);
    if (failed > 0)
      spdlog::warn(
          "{}: {} items did not end ok (truncated answers scored on their complete "
          "entries, the others as empty; docs/FORMATS.md, \"Statuses\")",
          run.config, failed);
    if (own < items.size())
      spdlog::info("{}: {} of the report's {} items{}", run.config, own, items.size(),
                   item_set == ItemSet::kUnion ? "; the others are scored as empty (missing)"
                                               : "; scored on those");
  }
  std::size_t floors = 0;
  for (const auto& name : split_list(o.floors)) {
    if (name == "none") continue;
    if (!is_predictor(name))
      throw CLI::ValidationError("--floors", "unknown predictor '" + name + "'");
    bool taken = false;
    for (const auto& r : runs) taken |= r.config == name;
    if (taken) {
      spdlog::info("floor '{}' is already a run; not repeated", name);
      continue;
    }
    PredictorOptions po;
    po.cache_dir = g.work;  // the cache `run` and `predictors` fill
    runs.push_back(predictor_run(name, ds, items, po));
    ++floors;
  }
  ReportOptions ro;
  ro.item_set = item_set;
  ro.bootstrap.resamples = o.resamples;
  ro.bootstrap.seed = o.seed;
  ro.paper = load_paper(o.paper);
  ro.title = o.title;
  Report report = build_report(runs, floors, items, ro);
  write_report(report, o.out);
  spdlog::info("wrote {}/report.md (+ report.csv, numbers.csv, report.json, plots)",
               o.out.string());
  if (!g.quiet) std::cout << render_tables(report.tables, TableFormat::kMarkdown);
  if (o.html) {
    if (o.results.empty()) throw CLI::ValidationError("--html", "needs at least one --results dir");
    view::SiteOptions so;
    so.work_dir = g.work;
    so.floors.clear();
    for (const auto& f : split_list(o.floors))
      if (f != "none") so.floors.push_back(f);
    so.resamples = o.resamples;
    so.seed = o.seed;
    so.paper = ro.paper;
    so.title = o.title;
    // The site shows results files of `run`; a plain predictions file has no lines to show.
    std::vector<std::filesystem::path> shown;
    for (const auto& p : o.results) {
      if (is_results_file(p))
        shown.push_back(p);
      else
        spdlog::warn(
            "--html: {} is a predictions file, not results of rar-eval run; not in the site",
            p.string());
    }
    if (shown.empty())
      throw DataError("--html: none of --results is a results file of rar-eval run");
    const view::SiteStats st = view::write_site(shown, ds, o.out / "site", so);
    spdlog::info("wrote {}/site/index.html ({} runs, {} item pages)", o.out.string(), st.runs,
                 st.item_pages);
  }

  if (!o.write_baseline.empty()) {
    write_file_atomic(o.write_baseline, baseline_json(baseline_of(report)).dump(2) + "\n");
    spdlog::info("wrote baseline {}", o.write_baseline.string());
  }
  if (!o.baseline.empty()) {
    Baseline base = read_baseline(o.baseline);
    auto failures = check_baseline(report, base, o.max_drop);
    if (!failures.empty()) {
      for (const auto& f : failures) spdlog::error("gate: {}", f.message());
      spdlog::error("gate: FAILED, {} of {} baseline cells ({})", failures.size(),
                    base.cells.size(), o.baseline.string());
      throw CLI::RuntimeError(kRuntime);
    }
    spdlog::info("gate: passed, {} baseline cells within {} of {}", base.cells.size(), o.max_drop,
                 o.baseline.string());
  }
}

}  // namespace

// The paper's published figures: the flag, else data/paper_results.json here or in the
// source tree this binary was built from.
nlohmann::json load_paper(const std::string& flag) {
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
  spdlog::warn("data/paper_results.json not found; the report leaves the paper out");
  return nullptr;
}

void add_report_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<ReportCliOptions>();
  auto* cmd = app.add_subcommand(
      "report",
      "Turn runs into a report: the paper's tables with its published figure beside ours, 95% "
      "bootstrap intervals for every macro figure, paired tests between methods, PNG plots, "
      "report.md + report.csv + numbers.csv + report.json in --out, beside the trivial floors.\n"
      "Every run is rescored from its predicted edges; items whose status is not ok count as "
      "empty predictions and are listed. Each method is scored on the items it was run on "
      "(--item-set own), on the items all runs have (intersection), or on every item of the "
      "report, those it lacks scored as empty and listed as missing (union); paired tests "
      "compare two methods on the items both have. Methods of a second or later --results "
      "are labelled by their run: 'zero-shot [runB]'.\n"
      "Regression gate: with --baseline FILE, exits with code 1 naming each table cell (table, "
      "method, metric, value, baseline, allowed drop) that fell more than --max-drop below the "
      "baseline, or that is missing; the cells of deterministic predictors (the floors, offline "
      "predictors) fail when they move more than --max-drop either way. Write a baseline with "
      "--write-baseline FILE.");
  cmd->add_option("-r,--results", o->results,
                  "A run: a directory holding results.jsonl, or a results / predictions .jsonl "
                  "file (repeatable)")
      ->type_name("PATH");
  cmd->add_option("--items", o->items,
                  "The report's items: comma-separated Category/name ids or categories, or all "
                  "(default: the items any run covers; all without runs); see --item-set");
  cmd->add_option("--item-set", o->item_set,
                  "Which items each method is scored on: own (the items it was run on), "
                  "intersection (those all runs have) or union (all the report's items; those "
                  "a run lacks are scored as empty and counted as Missing)")
      ->capture_default_str()
      ->check(CLI::IsMember({"own", "intersection", "union"}));
  cmd->add_option("--floors", o->floors, "Offline predictors scored beside (or none)")
      ->capture_default_str();
  cmd->add_option("-o,--out", o->out, "Directory for report.md, CSV, JSON and plots")
      ->capture_default_str()
      ->type_name("DIR");
  cmd->add_option("--resamples", o->resamples, "Bootstrap and permutation resamples")
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "Seed of the resampling")->capture_default_str();
  cmd->add_option("--paper", o->paper,
                  "The paper's published figures (default data/paper_results.json), or none")
      ->type_name("FILE");
  cmd->add_option("--title", o->title, "Heading of report.md")->capture_default_str();
  cmd->add_option("--baseline", o->baseline,
                  "Gate against this baseline: exit code 1 when a cell drops too far")
      ->type_name("FILE");
  cmd->add_option("--max-drop", o->max_drop, "Allowed drop below each baseline cell")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--write-baseline", o->write_baseline,
                  "Write this report's gated cells as a baseline file")
      ->type_name("FILE");
  cmd->add_flag("--html", o->html,
                "Also write the viewer's static site (as rar-eval view) into <out>/site");
  cmd->callback([&g, o] { run_report(g, *o); });
}

}  // namespace rar::cli
