// rar-eval trees: the assembly-tree table (issue 24): published tree directories scored like
// a run, beside the floors and the ground-truth-connections reference. The work is
// rar::build_tree_report (src/tree); this file only declares the flags.
#include <fmt/format.h>

#include <fstream>
#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar::cli {
namespace {

struct TreesOptions {
  std::vector<std::string> published;  // NAME=DIR
  std::string floors = "flat,chain,geometric,connections";
  std::string items = "all";
  std::string format = "md";
  std::filesystem::path json_out;
  int resamples = 10000;
  std::uint64_t seed = 1;
  bool no_derived_classes = false;
  double tolerance = 1e-3;
  unsigned jobs = 0;
};

void run_trees(const GlobalOptions& g, const TreesOptions& o) {
  const TableFormat format = parse_table_format(o.format);
  TreeReportOptions to;
  for (const auto& spec : o.published) {
    const auto eq = spec.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == spec.size())
      throw CLI::ValidationError("--published", "expected NAME=DIR, got '" + spec + "'");
    to.published.emplace_back(spec.substr(0, eq), spec.substr(eq + 1));
  }
  to.floors = split_list(o.floors);
  to.bootstrap.resamples = o.resamples;
  to.bootstrap.seed = o.seed;
  to.work_dir = g.work;
  to.derive_classes = !o.no_derived_classes;
  to.equivalence.tolerance = o.tolerance;
  to.workers = o.jobs;
  const Dataset ds = Dataset::load(data_dir(g));
  TreeReport r;
  try {
    r = build_tree_report(ds, ds.select(o.items), to);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError("--floors", e.what());
  }
  if (!o.json_out.empty()) write_file_atomic(o.json_out, r.json.dump(1) + "\n");
  if (format == TableFormat::kJson)
    std::cout << r.json.dump(1) << "\n";
  else
    std::cout << render_tables(r.tables, format);
}

}  // namespace

void add_trees_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<TreesOptions>();
  auto* cmd = app.add_subcommand(
      "trees",
      "Score assembly trees (docs/METRICS.md, \"Assembly trees\"): published per-item tree "
      "directories beside the floors and the GT-connections reference, with bootstrap intervals");
  cmd->add_option("--published", o->published,
                  "NAME=DIR: DIR/<Category>/<name>/tree.json per item (Manual2Skill's form: a JSON "
                  "string holding the nested list, or the list itself); repeatable");
  cmd->add_option("--floors", o->floors,
                  "Floors and references: flat, chain, geometric, connections")
      ->capture_default_str();
  cmd->add_option("--items", o->items, "Comma-separated item ids, or all")->capture_default_str();
  cmd->add_option("--format", o->format, "md, csv or json (json: every figure, per item too)")
      ->check(CLI::IsMember({"md", "csv", "json"}))
      ->capture_default_str();
  cmd->add_option("--json", o->json_out, "Also write the JSON document to this file");
  cmd->add_option("--resamples", o->resamples, "Bootstrap resamples")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "Seed of the resampling")->capture_default_str();
  cmd->add_flag("--no-derived-classes", o->no_derived_classes,
                "Do not derive interchangeable parts from the meshes where the official "
                "geometric_equivalence_relation is absent (every part its own class)");
  cmd->add_option("--tolerance", o->tolerance,
                  "Equivalence tolerance: Hausdorff distance / bounding-box diagonal")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("-j,--jobs", o->jobs, "Worker threads for mesh work (0 = all cores)")
      ->capture_default_str();
  cmd->callback([&g, o] { run_trees(g, *o); });
}

}  // namespace rar::cli
