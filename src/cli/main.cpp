// rar-eval: the command-line entry. Parses global flags, lets each subcommand file add its
// own, and turns exceptions into the exit codes (README.md, "Commands").
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdlib>
#include <exception>
#include <iostream>
#include <string>

#include "cli/commands.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/plugin.hpp"

namespace rar::cli {

std::filesystem::path data_dir(const GlobalOptions& g) {
  return g.data.empty() ? rar::default_data_dir() : g.data;
}

// After parsing, before the command runs: the whole command path ("dataset validate") for
// the plugin loader's errors, and the log level of -q / -v.
void on_parsed(const CLI::App& app, const GlobalOptions& g) {
  std::string command;
  for (const CLI::App* sub = &app; !sub->get_subcommands().empty();) {
    sub = sub->get_subcommands().front();
    command += (command.empty() ? "" : " ") + sub->get_name();
  }
  rar::plugin::set_command(command);
  spdlog::set_level(g.verbose ? spdlog::level::debug
                    : g.quiet ? spdlog::level::warn
                              : spdlog::level::info);
}

}  // namespace rar::cli

int main(int argc, char** argv) {
  using namespace rar::cli;
  // A write past the file size limit (ulimit -f) raises SIGXFSZ, whose default kills the
  // process with no message and no run_end. Ignored, the write fails with EFBIG, which the
  // writers report like a full disk: the run stops with the reason and keeps what it wrote.
  ::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{
      "rar-eval: evaluation harness for Retrieval-Augmented Robotics on IKEA-Manual.\n"
      "Predicts which furniture parts connect (from VLMs fed retrieved manuals, or offline\n"
      "predictors), scores them like the paper, and replays plans on a simulated Jetbot.",
      "rar-eval"};
  app.require_subcommand(1);
  // Global flags are accepted after the subcommand too (`rar-eval score --data D ...`):
  // subcommands made from here on inherit fallthrough, which hands the parent the options
  // they do not know.
  app.fallthrough();
  app.set_version_flag("--version", std::string("rar-eval 0.1.0"));

  GlobalOptions g;
  app.add_option("--data", g.data,
                 "Dataset root in the official IKEA-Manual layout (default: $RAR_DATA, else "
                 "./rar-data from tools/fetch-data.sh)")
      ->type_name("DIR");
  app.add_option("--work", g.work, "Work dir for derived assets (content-addressed)")
      ->capture_default_str()
      ->type_name("DIR");
  app.add_flag("-q,--quiet", g.quiet, "Only warnings and errors on stderr");
  app.add_flag("-v,--verbose", g.verbose, "Debug logging on stderr");

  add_dataset_commands(app, g);
  add_score_command(app, g);
  add_retrieve_command(app, g);
  add_tokenize_command(app, g);
  add_run_command(app, g);
  add_prepare_command(app, g);
  add_predictors_command(app, g);
  add_sim_command(app, g);
  add_report_command(app, g);
  add_view_command(app, g);
  add_trees_command(app, g);

  app.parse_complete_callback([&g, &app] { on_parsed(app, g); });
  auto logger = spdlog::stderr_color_mt("rar");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("%^%l%$: %v");
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // a subcommand chose its exit code and already said why
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kOk : kUsage;
  } catch (const rar::DataError& e) {
    rar::log::error("{}", e.what());
    return kData;
  } catch (const std::exception& e) {
    rar::log::error("{}", e.what());
    return kRuntime;
  }
  return kOk;
}
