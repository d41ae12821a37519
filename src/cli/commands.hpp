// Subcommands of rar-eval. Each file src/cli/cmd_<name>.cpp adds its subcommands to the
// app; main.cpp only calls these and maps exceptions to the exit codes (README.md, "Commands").
#pragma once

#include <CLI/CLI.hpp>
#include <filesystem>
#include <string>

namespace rar::cli {

// Exit codes (README.md, "Commands"): 0 ok, 1 runtime failure, 2 usage error, 3 data error.
enum ExitCode { kOk = 0, kRuntime = 1, kUsage = 2, kData = 3 };

// Options every subcommand shares; filled by main before the subcommand runs.
struct GlobalOptions {
  std::filesystem::path data;               // dataset root (--data / $RAR_DATA)
  std::filesystem::path work = "rar-work";  // derived assets (--work)
  bool quiet = false;
  bool verbose = false;
};

// Resolves --data: the flag, else rar::default_data_dir().
std::filesystem::path data_dir(const GlobalOptions& g);

void add_dataset_commands(CLI::App& app, GlobalOptions& g);    // dataset stats|validate|equivalence
void add_score_command(CLI::App& app, GlobalOptions& g);       // score
void add_retrieve_command(CLI::App& app, GlobalOptions& g);    // retrieve
void add_tokenize_command(CLI::App& app, GlobalOptions& g);    // tokenize
void add_run_command(CLI::App& app, GlobalOptions& g);         // run, merge
void add_prepare_command(CLI::App& app, GlobalOptions& g);     // prepare (assets)
void add_predictors_command(CLI::App& app, GlobalOptions& g);  // predictors sweep|contacts|score
void add_sim_command(CLI::App& app, GlobalOptions& g);         // sim
void add_report_command(CLI::App& app, GlobalOptions& g);      // report
void add_view_command(CLI::App& app, GlobalOptions& g);        // view
void add_trees_command(CLI::App& app, GlobalOptions& g);       // trees

}  // namespace rar::cli
