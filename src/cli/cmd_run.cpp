// rar-eval run: the benchmark (VLM methods against an OpenAI-compatible endpoint, and the
// offline predictors), resumable, shardable; rar-eval merge: joins shard results.
#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/config.hpp"
#include "rar/dataset.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar::cli {
namespace {

namespace fs = std::filesystem;

// --config, then every setting of the table (rar/run_settings.hpp).
struct RunFlags {
  fs::path config_file;
  RunSettings s;
};

// Applies a TOML config file (rar/config.hpp) to every setting the command line did not
// set, then checks every value: a usage error, before anything is written.
void apply_config_and_check(CLI::App& cmd, RunFlags& f) {
  try {
    if (!f.config_file.empty()) {
      apply_run_config_file(
          read_run_config(f.config_file), f.config_file.string(),
          [&cmd](const RunSetting& e) {
            const CLI::Option* opt = cmd.get_option_no_throw(e.flag());
            return opt && opt->count() > 0;
          },
          f.s);
    }
    check_run_settings(f.s);
  } catch (const DataError& e) {
    throw CLI::ValidationError(e.what());
  } catch (const SettingError& e) {
    throw CLI::ValidationError(e.what());
  }
}

// The last lines of `run`, then where the files are.
void print_run_summary(const RunTotals& t, const fs::path& out) {
  std::cout << "\n" << run_summary_text(t);
  std::cout << "results: " << (out / "results.jsonl").string()
            << ", tables: " << (out / "tables.md").string() << "\n";
}

void run_command(CLI::App& cmd, RunFlags& f, const GlobalOptions& g) {
  apply_config_and_check(cmd, f);
  const Dataset ds = Dataset::load(data_dir(g));
  RunTotals t;
  try {
    t = run_benchmark(f.s, ds, BenchmarkContext{data_dir(g), g.work, g.quiet});
  } catch (const SettingError& e) {
    throw CLI::ValidationError(e.what());
  }
  std::cout << read_file(f.s.out / "tables.md");
  print_run_summary(t, f.s.out);
  check_run_complete(t);
}

}  // namespace

void add_run_command(CLI::App& app, GlobalOptions& g) {
  auto f = std::make_shared<RunFlags>();
  CLI::App* cmd = app.add_subcommand(
      "run",
      "Run the benchmark: VLM methods against an OpenAI-compatible endpoint and/or offline "
      "predictors; results.jsonl is appended durably and a re-run resumes");
  cmd->add_option("--config", f->config_file,
                  "TOML file whose keys are these flags' long names (flags override it); "
                  "[prices.\"MODEL\"] input_per_mtok/output_per_mtok give costs")
      ->check(CLI::ExistingFile);
  // Every other option: one per entry of the run settings table.
  add_run_settings(*cmd, f->s, [](const RunSetting&) { return true; });
  cmd->callback([cmd, f, &g] { run_command(*cmd, *f, g); });

  auto inputs = std::make_shared<std::vector<fs::path>>();
  auto merge_out = std::make_shared<fs::path>("rar-results");
  CLI::App* merge = app.add_subcommand(
      "merge", "Join the results of shards (dirs or results.jsonl files) into one results dir");
  merge->add_option("inputs", *inputs, "Shard results dirs or files")
      ->required()
      ->check(CLI::ExistingPath);
  merge->add_option("--out", *merge_out, "Merged results dir")->capture_default_str();
  auto allow_partial = std::make_shared<bool>(false);
  merge->add_flag("--allow-partial", *allow_partial,
                  "Merge even when a shard of the split is missing: its items are counted as "
                  "missing and summary.json names the absent shards");
  merge->callback([inputs, merge_out, allow_partial, &g] {
    Dataset ds = Dataset::load(data_dir(g));
    int n = 0;
    try {
      n = merge_results(*inputs, *merge_out, ds, *allow_partial);
    } catch (const std::invalid_argument& e) {  // not one run's shards: the inputs given
      throw CLI::ValidationError(e.what());
    }
    std::cout << read_file(*merge_out / "tables.md");
    std::cout << "merged " << n << " item lines from " << inputs->size() << " inputs into "
              << (*merge_out / "results.jsonl").string() << "\n";
  });
}

}  // namespace rar::cli
