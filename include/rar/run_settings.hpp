// The settings of `rar-eval run`, declared once (in the spirit of llama.cpp's common_arg):
// one table entry per setting holds its name (the long flag without "--", the TOML key of
// --config and the key of the run line's `config`), its type, help text, valid range or
// allowed values, and whether it shapes requests (and of which methods). From the table
// come the CLI options of `run` (one loop in src/cli), the keys the config file may hold,
// the typed `config` JSON of the run line and the check of every value.
//
//   RunSettings s;                                        // every default
//   set_run_setting(*find_run_setting("dpi"), "150", s);  // parsed and checked
//   nlohmann::json config = run_settings_json(s);         // {"dpi": 150, "k": [3], ...}
#pragma once

#include <filesystem>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include "rar/config.hpp"
#include "rar/dataset.hpp"
#include "rar/methods.hpp"
#include "rar/vlm.hpp"

namespace rar {

struct RunConfig;
struct MaterialOptions;

// --shard i/n: shard `index` of `count` (0-based).
struct Shard {
  int index = 0;
  int count = 1;
};

// Every value of `rar-eval run` (the defaults are the flags' defaults).
struct RunSettings {
  std::vector<std::string> methods;  // empty: the offline predictors
  // The tasks the methods are asked (task_registry(): connections, tree); offline
  // predictors answer connections.
  std::vector<std::string> tasks{kConnectionsTask};
  bool no_prepare = false;
  std::vector<std::string> items{"all"};
  int limit = 0;  // the first N selected items; 0 = all
  std::vector<int> ks{3};
  std::vector<std::string> retrieval{"within"};
  std::optional<Shard> shard;
  std::filesystem::path out = "rar-results";
  std::string progress = "auto";  // auto | bar | plain
  std::filesystem::path prompts;
  std::filesystem::path cache;  // default <work>/vlm-cache.sqlite
  bool no_cache = false, refresh = false;
  int dpi = 100;
  std::string rag_retriever = "clip", rag_query = "text";
  std::filesystem::path clip_model, clip_vocab;
  EndpointOptions endpoint;  // seed and json_schema are set from the two below
  // --concurrency: N, or auto[:START:MIN:MAX] (adaptive; EndpointOptions::adaptive); the
  // endpoint's concurrency fields are set from it.
  std::string concurrency = "8";
  long seed = -1;  // -1: none
  bool no_json_schema = false;
  int max_consecutive_errors = 5;
  // --samples N: each (config, item) asked N times (docs/METRICS.md, "Repeated samples").
  int samples = 1;
  // The cost cap (docs/VLM.md "Cost estimate and cap"): refuse to start when the estimate
  // is above it (unless yes), stop sending when the billed sum reaches it. 0: none.
  double max_cost = 0;
  bool yes = false;
  // Batch API runs (docs/VLM.md "Batch runs"): --batch submits the requests as batches;
  // --batch-cancel, --batch-export and --batch-import imply it.
  bool batch = false, batch_cancel = false;
  std::filesystem::path batch_export, batch_import;
  int batch_max_lines = 50000;        // lines per input file (the API's limit)
  int batch_max_bytes = 200'000'000;  // bytes per input file (the API's limit: 200 MB)
  double batch_poll_s = 10, batch_poll_max_s = 300;
  bool batch_mode() const {
    return batch || batch_cancel || !batch_export.empty() || !batch_import.empty();
  }
};

enum class SettingType { kBool, kInt, kReal, kText, kPath, kIntList, kTextList, kShard };
std::string to_string(SettingType t);  // "bool", "int", "real", "text", "path", "int list", ...

// Where an entry's value lives in RunSettings.
using SettingRef =
    std::variant<bool*, int*, long*, double*, std::string*, std::filesystem::path*,
                 std::vector<int>*, std::vector<std::string>*, std::optional<Shard>*>;

// Which configs a setting shapes the requests of.
enum class Shapes {
  kNone,      // not what is asked (where results go, how fast, which cache)
  kVlm,       // every VLM method
  kExamples,  // the methods that retrieve examples (MethodSpec::uses_example_retrieval)
  kTakesK,    // the methods that take k (in the config id)
  kTakesScope,
};

struct RunSetting {
  std::string name;  // "max-retries": the flag is --max-retries, the TOML key max-retries
  SettingType type;
  SettingRef (*ref)(RunSettings&);
  std::string help;
  std::string value_name;  // in --help: "INT", "i/n", "PEM"; empty = from the type
  // Valid numbers (of an int or real, or of each element of an int list): min..max, and
  // min itself excluded when min_open ("> 0").
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_open = false;
  // Allowed values of a text (or of each element of a text list); empty = any.
  std::function<std::vector<std::string>()> choices;
  bool unset_ok = false;   // a text with choices may also be empty (not set)
  bool non_empty = false;  // a list that must hold at least one element
  bool endpoint = false;   // one of the endpoint flags `sim --closed-loop` takes too
  Shapes shapes = Shapes::kNone;
  // Its key in a config's settings (config_fingerprints), dotted into objects
  // ("images.max_side"); empty when it shapes requests but is not fingerprinted, with why.
  std::string fingerprint;
  std::string not_fingerprinted;

  std::string flag() const { return "--" + name; }
  std::string toml_key() const { return name; }
  // "36..600", "> 0", "one of jpeg, png", "a non-empty list"; empty when anything goes.
  std::string valid_text() const;
};

// Every setting of `run`, in --help order (--config, the file itself, is the CLI's).
const std::vector<RunSetting>& run_settings_table();
// The entry named `name` (without --), or nullptr.
const RunSetting* find_run_setting(const std::string& name);

// A value that is not valid for its setting: the message names the flag, the value and
// what is valid.
class SettingError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Parses `text` as the flags take it (lists comma-separated, tokens trimmed, empty ones
// dropped; a shard "i/n") into `s` and checks it. Throws SettingError.
void set_run_setting(const RunSetting& setting, const std::string& text, RunSettings& s);
// Throws SettingError when the entry's value in `s` is out of its range.
void check_run_setting(const RunSetting& setting, RunSettings& s);
// Every entry; then settings that exclude each other (--no-cache and --refresh).
void check_run_settings(RunSettings& s);
// The value as a flag would give it ("1,3", "0/4", "100"): --help's default.
std::string run_setting_text(const RunSetting& setting, RunSettings& s);
// The value typed: true, 100, 0.5, "text", [1, 3], {"index": 0, "count": 4} (null: no shard).
nlohmann::json run_setting_json(const RunSetting& setting, RunSettings& s);
// The run line's `config`: every entry by name, typed, plus "prices".
nlohmann::json run_settings_json(RunSettings& s);

// Applies a --config file to `s`: every key must be an entry's TOML key; a key for which
// `given(entry)` is true (set on the command line) is skipped, the command line wins; a
// bool takes true/false only and the others no true/false. Prices go to
// s.endpoint.prices. Throws SettingError "source:line: key: reason".
void apply_run_config_file(const RunConfigFile& file, const std::string& source,
                           const std::function<bool(const RunSetting&)>& given, RunSettings& s);

// --concurrency's text into `e` (concurrency, adaptive, min, max). Throws SettingError.
void parse_concurrency(const std::string& text, EndpointOptions& e);
// The endpoint options the run sends with: s.endpoint with the seed and JSON-schema choice.
EndpointOptions run_endpoint(const RunSettings& s);

// Renders every prompt template the VLM configs of `configs` render (and clip_query when
// example retrieval queries text) once for `fixture`, with stand-in material (no page or
// image is made, no retriever asked), so that a broken template is found before anything
// is written. Throws SetupError naming the config and the template.
void check_prompt_templates(const Dataset& dataset, const std::vector<RunConfig>& configs,
                            const PromptSet& prompts, const Item& fixture,
                            const MaterialOptions& materials);

}  // namespace rar
