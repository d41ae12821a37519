// rar-eval report: turn runs into the report a researcher reads (tables beside the paper,
// intervals, paired tests, plots) and, for CI, gate them against a committed baseline.
#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/tree.hpp"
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

// The viewer's site of the report's runs in <out>/site (--html): results files only, a
// plain predictions file has no lines to show.
void write_report_site(const Dataset& ds, const GlobalOptions& g, const ReportCliOptions& o,
                       const nlohmann::json& paper) {
  if (o.results.empty()) throw CLI::ValidationError("--html", "needs at least one --results dir");
  view::SiteOptions so;
  so.work_dir = g.work;
  so.floors.clear();
  for (const auto& f : split_list(o.floors))
    if (f != "none") so.floors.push_back(f);
  so.resamples = o.resamples;
  so.seed = o.seed;
  so.paper = paper;
  so.title = o.title;
  std::vector<std::filesystem::path> shown;
  for (const auto& p : o.results) {
    if (is_results_file(p))
      shown.push_back(p);
    else
      rar::log::warn(
          "--html: {} is a predictions file, not results of rar-eval run; not in the site",
          p.string());
  }
  if (shown.empty()) throw DataError("--html: none of --results is a results file of rar-eval run");
  const view::SiteStats st = view::write_site(shown, ds, o.out / "site", so);
  rar::log::info("wrote {}/site/index.html ({} runs, {} item pages)", o.out.string(), st.runs,
                 st.item_pages);
}

void run_report(const GlobalOptions& g, const ReportCliOptions& o) {
  if (o.resamples < 1) throw CLI::ValidationError("--resamples", "must be at least 1");
  const ItemSet item_set = parse_item_set(o.item_set);  // the flag's check admits only these
  Dataset ds = Dataset::load(data_dir(g));
  ReportInputs in;
  try {
    in = gather_report_inputs(ds, o.results, o.items, item_set, split_list(o.floors), g.work);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError("--floors", e.what());
  }
  ReportOptions ro;
  ro.item_set = item_set;
  ro.bootstrap.resamples = o.resamples;
  ro.bootstrap.seed = o.seed;
  ro.paper = load_paper_figures(o.paper);
  ro.title = o.title;
  Report report = build_report(in.runs, in.floors, in.items, ro);
  add_report_tree_tables(report, o.results, in.items);  // the tree task's configs
  write_report(report, o.out);
  rar::log::info("wrote {}/report.md (+ report.csv, numbers.csv, report.json, plots)",
                 o.out.string());
  if (!g.quiet) std::cout << render_tables(report.tables, TableFormat::kMarkdown);
  if (o.html) write_report_site(ds, g, o, ro.paper);
  if (!o.write_baseline.empty()) {
    write_file_atomic(o.write_baseline, baseline_json(baseline_of(report)).dump(2) + "\n");
    rar::log::info("wrote baseline {}", o.write_baseline.string());
  }
  if (!o.baseline.empty() && !gate_passes(report, o.baseline, o.max_drop))
    throw CLI::RuntimeError(kRuntime);
}

}  // namespace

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
