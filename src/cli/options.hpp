// Option groups the subcommands share, so that two commands taking the same thing take it
// with the same flags and the same help.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "rar/run_settings.hpp"
#include "rar/vlm.hpp"

namespace rar::cli {

// A comma list as the flags take it ("a, b,,c" -> a, b, c): tokens trimmed of spaces,
// empty ones dropped. The one splitter of the CLI.
std::vector<std::string> split_list(const std::string& s);

// One CLI option per entry of the run settings table (rar/run_settings.hpp) that `keep`
// selects, bound to `s`: its flag, help (with the valid range), default (from `s`) and
// type name; a value is parsed and checked by the table (set_run_setting) as it is
// given, a bad one a usage error naming the flag; then `after` runs. `s` must outlive
// `cmd`'s parse.
void add_run_settings(CLI::App& cmd, RunSettings& s,
                      const std::function<bool(const RunSetting&)>& keep,
                      const std::function<void()>& after = {});

// The endpoint flags of the settings table (RunSetting::endpoint: --base-url, --model,
// --api-key-env, --azure*, sampling, timeouts, TLS, retries, rate limits and the image
// encoding), bound to `e`. `run` takes them with the rest of the table; `sim
// --closed-loop` takes them alone. The defaults shown are those of `e` when this is
// called, so a command with other defaults sets them first.
void add_endpoint_options(CLI::App& cmd, EndpointOptions& e);

}  // namespace rar::cli
