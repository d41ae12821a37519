// Option groups the subcommands share, so that two commands taking the same thing take it
// with the same flags and the same help.
#pragma once

#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "rar/vlm.hpp"

namespace rar::cli {

// A comma list as the flags take it ("a, b,,c" -> a, b, c): tokens trimmed of spaces,
// empty ones dropped. The one splitter of the CLI.
std::vector<std::string> split_list(const std::string& s);

// The flags of an OpenAI-compatible endpoint, bound to `e` (rar/vlm.hpp): --base-url,
// --model, --api-key-env, --azure*, sampling, timeouts, TLS, retries, rate limits and the
// image encoding. `run` and `sim --closed-loop` both take them; the defaults shown are
// those of `e` when this is called, so a command with other defaults sets them first.
void add_endpoint_options(CLI::App& cmd, EndpointOptions& e);

}  // namespace rar::cli
