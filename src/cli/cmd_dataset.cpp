// rar-eval dataset stats | validate | equivalence
#include <fmt/format.h>

#include <atomic>
#include <fstream>
#include <iostream>
#include <mutex>

#include "cli/commands.hpp"
#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/mesh.hpp"
#include "rar/plugin.hpp"
#include "rar/report.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar::cli {
namespace {

struct StatsOptions {
  std::string format = "md";
};

void run_stats(const GlobalOptions& g, const StatsOptions& o) {
  TableFormat format = parse_table_format(o.format);
  Dataset ds = Dataset::load(data_dir(g));
  if (format == TableFormat::kJson) {
    std::cout << dataset_stats_json(ds).dump(2) << "\n";
  } else {
    std::cout << render_tables(dataset_tables(ds), format);
  }
}

struct ValidateOptions {
  bool strict = false;
  unsigned jobs = 0;
};

int run_validate(const GlobalOptions& g, const ValidateOptions& o) {
  Dataset ds = Dataset::load(data_dir(g));
  struct Job {
    const Item* item;
    int part;  // -1 for a manual
    std::filesystem::path path;
  };
  std::vector<Job> jobs;
  std::vector<std::string> missing;
  for (const auto& it : ds.items()) {
    for (int i = 0; i < it.parts_ct; ++i) {
      if (it.assets.meshes[i].empty())
        missing.push_back(
            fmt::format("{}: part {} mesh missing (parts/{}/{:02d}.obj)", it.id(), i, it.id(), i));
      else
        jobs.push_back({&it, i, it.assets.meshes[i]});
    }
    if (it.assets.manuals.empty())
      missing.push_back(fmt::format("{}: no manual (pdfs/{}/0.pdf)", it.id(), it.id()));
    for (const auto& m : it.assets.manuals) jobs.push_back({&it, -1, m});
  }
  std::vector<std::string> problems(jobs.size());
  parallel_for(jobs.size(), o.jobs, [&](std::size_t k) {
    const Job& j = jobs[k];
    if (j.part < 0) {  // opened by poppler, with the checks the page renderer makes
      try {
        pdf_page_count(j.path);
      } catch (const plugin::LoadError&) {
        throw;  // no PDF reader: not this file's fault
      } catch (const std::exception& e) {
        problems[k] = fmt::format("{}: manual {}", j.item->id(), e.what());
      }
      return;
    }
    try {
      TriangleMesh m = load_mesh(j.path);
      if (m.vertices.size() < 3)
        problems[k] = fmt::format("{}: part {}: fewer than 3 vertices", j.item->id(), j.part);
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: not this file's fault
    } catch (const std::exception& e) {
      problems[k] = fmt::format("{}: part {}: {}", j.item->id(), j.part, e.what());
    }
  });
  int bad = 0;
  for (const auto& p : problems)
    if (!p.empty()) std::cout << "error: " << p << "\n", ++bad;
  for (const auto& m : missing) std::cout << "missing: " << m << "\n";
  std::cout << fmt::format("validate: {} items, {} files checked, {} unreadable, {} missing\n",
                           ds.items().size(), jobs.size(), bad, missing.size());
  if (bad > 0 || (o.strict && !missing.empty())) return kData;
  return kOk;
}

struct EquivalenceCliOptions {
  std::string items = "all";
  std::string format = "md";
  double tolerance = 1e-3;
  unsigned jobs = 0;
};

void run_equivalence(const GlobalOptions& g, const EquivalenceCliOptions& o) {
  const TableFormat format = parse_table_format(o.format);
  const Dataset ds = Dataset::load(data_dir(g));
  const auto items = ds.select(o.items);
  EquivalenceOptions eo;
  eo.tolerance = o.tolerance;
  eo.cache_dir = g.work;
  eo.workers = o.jobs;
  const auto derived = derive_equivalences(items, eo);
  if (format == TableFormat::kJson) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& e : derived) j.push_back(equivalence_json(e));
    std::cout << j.dump(1) << "\n";
  } else {
    std::cout << render_tables(equivalence_tables(items, derived), format);
  }
}

}  // namespace

void add_dataset_commands(CLI::App& app, GlobalOptions& g) {
  auto* ds = app.add_subcommand("dataset", "Inspect the dataset: statistics and file checks");
  ds->require_subcommand(1);

  auto stats_opts = std::make_shared<StatsOptions>();
  auto* stats =
      ds->add_subcommand("stats",
                         "Print the paper's dataset tables computed from the data (items, parts, "
                         "connections, per category, per part-count bucket)");
  stats->add_option("--format", stats_opts->format, "md, csv or json")
      ->check(CLI::IsMember({"md", "csv", "json"}))
      ->capture_default_str();
  stats->callback([&g, stats_opts] { run_stats(g, *stats_opts); });

  auto val_opts = std::make_shared<ValidateOptions>();
  auto* val = ds->add_subcommand(
      "validate",
      "Open and parse every item's meshes and check its manuals; list what is missing. "
      "Exit 3 when a present file is unreadable (or, with --strict, when any is missing)");
  val->add_flag("--strict", val_opts->strict, "Missing files are errors too");
  val->add_option("-j,--jobs", val_opts->jobs, "Worker threads (0 = all cores)")
      ->capture_default_str();
  val->callback([&g, val_opts] {
    int rc = run_validate(g, *val_opts);
    if (rc != kOk) throw CLI::RuntimeError(rc);
  });

  auto eq_opts = std::make_shared<EquivalenceCliOptions>();
  auto* eq = ds->add_subcommand(
      "equivalence",
      "Derive classes of interchangeable (identical) parts from the meshes, cached in the work "
      "dir (docs/METRICS.md, \"Interchangeable parts\"); mirror twins are listed, not merged");
  eq->add_option("--items", eq_opts->items, "Comma-separated item ids, or all")
      ->capture_default_str();
  eq->add_option("--format", eq_opts->format, "md, csv or json")
      ->check(CLI::IsMember({"md", "csv", "json"}))
      ->capture_default_str();
  eq->add_option(
        "--tolerance", eq_opts->tolerance,
        "Symmetric Hausdorff distance / bounding-box diagonal below which two parts are equal")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  eq->add_option("-j,--jobs", eq_opts->jobs, "Worker threads over items (0 = all cores)")
      ->capture_default_str();
  eq->callback([&g, eq_opts] { run_equivalence(g, *eq_opts); });
}

}  // namespace rar::cli
