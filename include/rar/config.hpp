// The `rar-eval run` config file: TOML whose top-level keys are the run's long flag names
// without dashes (base-url = "https://...", k = [1, 3, 5]) and whose [prices."model"]
// tables give list prices. This stage only reads and checks the file's shape; which keys
// exist and what their values mean is the run settings table's business
// (rar/run_settings.hpp, apply_run_config_file; flags override the file).
//
//   RunConfigFile cfg = read_run_config("bench.toml");
//   for (const ConfigSetting& s : cfg.settings) ...;   // s.key, s.value
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace rar {

// One top-level key. Strings, integers, floats and booleans become their text; an array
// of them becomes its elements joined by commas, the way the flags take lists.
struct ConfigSetting {
  std::string key;
  std::string value;
  bool is_bool = false;  // the value was a TOML boolean: "true" or "false"
  int line = 0;          // where the key is, for error messages
};

struct ModelPrice {
  double input_per_mtok = 0;   // USD per million prompt tokens
  double output_per_mtok = 0;  // USD per million completion tokens
  // USD per million prompt tokens the server served from its prompt cache
  // (usage.prompt_tokens_details.cached_tokens); < 0: not given, they cost input_per_mtok.
  double cached_input_per_mtok = -1;
  // USD per million tokens of a Batch API answer; < 0: not given (priced at list).
  double batch_input_per_mtok = -1;
  double batch_output_per_mtok = -1;
};

struct RunConfigFile {
  std::vector<ConfigSetting> settings;       // in file order, "prices" excluded
  std::map<std::string, ModelPrice> prices;  // by model name
};

// Parses config text; `source` names it in errors. Throws rar::DataError as
// "source:line:column: reason" for TOML syntax errors, and "source:line: key: reason" for
// a value of the wrong shape (a table where a value belongs, nested arrays, a price that
// is not a non-negative number, an unknown key in a price table).
RunConfigFile parse_run_config(std::string_view text, const std::string& source);

// The same for a file; a missing or unreadable file is a rar::DataError naming it.
RunConfigFile read_run_config(const std::filesystem::path& file);

}  // namespace rar
