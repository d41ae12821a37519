// rar-eval run: the benchmark (VLM methods against an OpenAI-compatible endpoint, and the
// offline predictors), resumable, shardable; rar-eval merge: joins shard results.
#include <signal.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <iostream>
#include <mutex>
#include <thread>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/config.hpp"
#include "rar/dataset.hpp"
#include "rar/dir_lock.hpp"
#include "rar/methods.hpp"
#include "rar/predictors.hpp"
#include "rar/retrieval.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// Set by SIGINT/SIGTERM; a lock-free atomic is safe to store from a signal handler.
std::atomic<bool> g_stop_requested{false};
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void on_stop_signal(int) { g_stop_requested.store(true); }

struct RunFlags {
  fs::path config_file;
  std::string methods;  // empty: offline predictors when no endpoint
  bool no_prepare = false;
  std::string items = "all";
  int limit = 0;  // the first N selected items; 0 = all
  std::string ks = "3";
  std::string retrieval = "within";
  std::string shard;
  fs::path out = "rar-results";
  std::string progress = "auto";  // auto | bar | plain
  fs::path prompts;
  fs::path cache;  // default <work>/vlm-cache.sqlite
  bool no_cache = false, refresh = false;
  int dpi = 100;
  std::string rag_retriever = "clip", rag_query = "text";
  fs::path clip_model, clip_vocab;
  EndpointOptions endpoint;
  long seed = -1;
  bool no_json_schema = false;
  int max_consecutive_errors = 5;
};

// The registry's method names that `keep` selects: "a, b and c".
template <typename Keep>
std::string joined_names(Keep keep, const std::string& last_sep) {
  std::vector<std::string> names;
  for (const MethodSpec& m : method_registry())
    if (keep(m)) names.push_back(m.name);
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i)
    out += (i == 0 ? "" : i + 1 == names.size() ? last_sep : ", ") + names[i];
  return out;
}

// Applies a TOML config file (rar/config.hpp) to every option of `cmd` that the command
// line did not set: the command line wins.
void apply_config_file(CLI::App& cmd, const fs::path& file, EndpointOptions& endpoint) {
  RunConfigFile cfg;
  try {
    cfg = read_run_config(file);
  } catch (const DataError& e) {
    throw CLI::ValidationError(e.what());
  }
  for (const auto& [model, p] : cfg.prices)
    endpoint.prices[model] = Price{p.input_per_mtok, p.output_per_mtok, p.cached_input_per_mtok};
  for (const ConfigSetting& s : cfg.settings) {
    const std::string where = fmt::format("{}:{}: {}", file.string(), s.line, s.key);
    CLI::Option* opt = cmd.get_option_no_throw("--" + s.key);
    if (!opt || s.key == "config")
      throw CLI::ValidationError(where +
                                 ": unknown key (keys are the long flags of 'rar-eval run', "
                                 "without --)");
    if (opt->count() > 0) continue;  // the command line wins
    std::string value = s.value;
    if (opt->get_expected_min() == 0) {  // a flag
      if (!s.is_bool) throw CLI::ValidationError(where + ": must be true or false");
      if (value == "false") continue;
    } else if (s.is_bool) {
      throw CLI::ValidationError(where + ": takes a value, not true/false");
    }
    opt->add_result(value);
    try {
      opt->run_callback();
    } catch (const CLI::ParseError& e) {
      throw CLI::ValidationError(where + ": " + e.what());
    }
  }
}

// Every flag of the run as it took effect, for the results file: flags as booleans, options
// declared as integers or reals (CLI11's type name INT, UINT or FLOAT) as JSON numbers, every
// other option (text, paths, comma lists, i/n) as the string given.
json effective_config(CLI::App& cmd, const EndpointOptions& endpoint) {
  auto typed = [](const CLI::Option* opt, const std::string& value) -> json {
    std::string type = opt->get_type_name();
    type = type.substr(0, type.find(':'));  // validators append ":WHAT THEY CHECK"
    try {
      std::size_t end = 0;
      if (type == "INT") {
        long long i = std::stoll(value, &end);
        if (end == value.size()) return i;
      } else if (type == "UINT") {
        unsigned long long u = std::stoull(value, &end);
        if (end == value.size() && value.find('-') == std::string::npos) return u;
      } else if (type == "FLOAT") {
        double d = std::stod(value, &end);
        if (end == value.size() && std::isfinite(d)) return d;
      }
    } catch (const std::logic_error&) {  // not a number after all: kept as given
    }
    return value;
  };
  json cfg = json::object();
  for (const CLI::Option* opt : cmd.get_options()) {
    std::string name = opt->get_single_name();
    if (name.empty() || name == "help" || name == "config") continue;
    if (opt->count() > 0) {
      std::string joined;
      for (const std::string& r : opt->results()) joined += (joined.empty() ? "" : ",") + r;
      cfg[name] = opt->get_expected_min() == 0 ? json(true) : typed(opt, joined);
    } else {
      cfg[name] = opt->get_expected_min() == 0 ? json(false) : typed(opt, opt->get_default_str());
    }
  }
  json prices = json::object();
  for (const auto& [model, p] : endpoint.prices)
    prices[model] = {{"input_per_mtok", p.input_per_mtok},
                     {"output_per_mtok", p.output_per_mtok},
                     {"cached_input_per_mtok",
                      p.cached_input_per_mtok < 0 ? json() : json(p.cached_input_per_mtok)}};
  cfg["prices"] = prices;
  return cfg;
}

// The last lines of `run`, then where the files are.
void print_run_summary(const RunTotals& t, const fs::path& out) {
  std::cout << "\n" << run_summary_text(t);
  std::cout << "results: " << (out / "results.jsonl").string()
            << ", tables: " << (out / "tables.md").string() << "\n";
}

void run_command(CLI::App& cmd, RunFlags& f, const GlobalOptions& g) {
  if (!f.config_file.empty()) apply_config_file(cmd, f.config_file, f.endpoint);
  if (f.seed >= 0) f.endpoint.seed = f.seed;
  f.endpoint.json_schema = !f.no_json_schema;
  if (f.no_cache && f.refresh)
    throw CLI::ValidationError("--no-cache and --refresh exclude each other");

  std::pair<int, int> shard{0, 1};
  if (!f.shard.empty()) {
    try {
      shard = parse_shard(f.shard);
    } catch (const std::invalid_argument& e) {
      throw CLI::ValidationError(e.what());
    }
  }
  // One run per --out at a time, held to the end (tables included): a second one would
  // ask, and bill, every pair again. Taken before the pre-flight so it is refused at once.
  const DirLock out_lock(f.out, "this run");
  Dataset ds = Dataset::load(data_dir(g));
  std::vector<const Item*> items = ds.select(f.items);
  if (f.limit > 0 && items.size() > static_cast<std::size_t>(f.limit))
    items.resize(static_cast<std::size_t>(f.limit));
  if (!f.shard.empty()) {
    items = shard_items(items, shard.first, shard.second);
    spdlog::info("shard {}/{}: {} items", shard.first, shard.second, items.size());
  }

  const bool have_endpoint = !f.endpoint.base_url.empty();
  std::vector<std::string> names = split_list(f.methods);
  if (names.empty()) {
    names = predictor_names();
    // The main job with no model: the assets a VLM run would send are prepared too, so the
    // work dir is ready for one (a failed item is reported there and does not stop the run).
    if (!have_endpoint && !f.no_prepare) prepare_assets(g, f.items);
    if (!have_endpoint)
      std::cout << "No VLM endpoint configured: running the offline predictors only. The "
                   "methods "
                << joined_names([](const MethodSpec&) { return true; }, " and ")
                << " need one: --base-url URL --model NAME [--api-key-env VAR] (or "
                   "base-url/model in a --config TOML file), e.g. --base-url "
                   "https://api.openai.com/v1 --model gpt-4o\n";
  }
  std::vector<int> ks;
  for (const std::string& k : split_list(f.ks)) {
    try {
      ks.push_back(std::stoi(k));
    } catch (const std::exception&) {
      throw CLI::ValidationError("--k: '" + k + "' is not an integer");
    }
  }
  std::vector<RetrievalScope> scopes;
  std::vector<RunConfig> configs;
  try {
    for (const std::string& s : split_list(f.retrieval)) scopes.push_back(parse_retrieval_scope(s));
    configs = expand_run_configs(names, ks, scopes);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError(e.what());
  }
  bool needs_vlm = false;
  for (const RunConfig& c : configs) needs_vlm |= c.needs_endpoint();
  if (needs_vlm && (!have_endpoint || f.endpoint.model.empty()))
    throw CLI::ValidationError(
        "the VLM methods need an endpoint: --base-url URL and --model NAME (API key from the "
        "variable named by --api-key-env, default OPENAI_API_KEY)");

  std::unique_ptr<VlmClient> client;
  std::unique_ptr<MaterialSource> materials;
  std::optional<PromptSet> prompts;
  std::string fingerprint;
  std::map<std::string, ConfigSettings> config_settings;
  if (needs_vlm) {
    prompts = PromptSet::load(f.prompts.empty() ? PromptSet::default_dir() : f.prompts);
    CacheOptions cache;
    cache.path = f.cache.empty() ? g.work / "vlm-cache.sqlite" : f.cache;
    cache.mode = f.no_cache ? CacheMode::kOff : f.refresh ? CacheMode::kRefresh : CacheMode::kUse;
    try {
      client = std::make_unique<VlmClient>(f.endpoint, cache, g.work);
    } catch (const std::invalid_argument& e) {
      throw CLI::ValidationError(e.what());
    }
    MaterialOptions mo;
    mo.work_dir = g.work;
    mo.dpi = f.dpi;
    mo.rag_retriever = f.rag_retriever;
    mo.rag_query = f.rag_query;
    mo.clip_model = f.clip_model;
    mo.clip_vocab = f.clip_vocab;
    mo.clip_query_template = prompts->text("clip_query");  // follows --prompts
    materials = make_stage_materials(ds, mo);
    try {
      preflight(*client, *materials, configs, g.quiet);
    } catch (const SetupError& e) {  // a flag to change: a usage error
      throw CLI::ValidationError(e.what());
    }
    fingerprint = run_fingerprint(f.endpoint, mo, configs, prompts->legacy_digest()).hex();
    config_settings = config_fingerprints(f.endpoint, mo, configs, *prompts);
  }

  RunnerOptions ro;
  ro.work_dir = g.work;
  ro.out_dir = f.out;
  ro.workers = static_cast<unsigned>(std::max(1, f.endpoint.concurrency));
  ro.effective_config = effective_config(cmd, f.endpoint);
  ro.effective_config["data"] = data_dir(g).string();
  ro.effective_config["work"] = g.work.string();
  ro.fingerprint = fingerprint;
  ro.config_settings = config_settings;
  ro.quiet = g.quiet;
  ro.max_consecutive_api_errors = f.max_consecutive_errors;
  ro.progress_bar = f.progress == "bar" || (f.progress == "auto" && ::isatty(STDERR_FILENO));

  // SIGINT/SIGTERM: stop taking new items, cancel what is in flight, keep what is done.
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  // A signal handler may only set a flag; this thread turns it into a cancellation. It
  // polls every 50 ms and wakes at once when the run ends, so it never delays the exit.
  std::atomic<bool> stop{false};
  bool finished = false;
  std::mutex finished_mu;
  std::condition_variable finished_cv;
  std::thread watcher([&] {
    std::unique_lock lock(finished_mu);
    while (!finished_cv.wait_for(lock, std::chrono::milliseconds(50), [&] { return finished; })) {
      if (g_stop_requested && !stop) {
        spdlog::warn("stopping: finishing nothing new, keeping every result written so far");
        stop = true;
        if (client) client->cancel();
      }
    }
  });
  auto end_watcher = [&] {
    {
      std::lock_guard lock(finished_mu);
      finished = true;
    }
    finished_cv.notify_all();
    watcher.join();
  };
  RunTotals t;
  try {
    Runner runner(ds, ro, client.get(), materials.get(), prompts ? &*prompts : nullptr);
    t = runner.run(configs, items, stop);
  } catch (...) {
    end_watcher();
    throw;
  }
  end_watcher();

  ResultsFile results = read_results(f.out / "results.jsonl");
  std::vector<std::string> ids;
  for (const RunConfig& c : configs) ids.push_back(c.id());
  write_tables(f.out, results, ids, items, ds);
  std::cout << read_file(f.out / "tables.md");
  print_run_summary(t, f.out);
  if (!t.breaker.empty())
    throw std::runtime_error("stopped: " + t.breaker +
                             ". Finished results are kept; fix the endpoint, then run the same "
                             "command to resume");
  if (t.interrupted) {
    std::cout << "interrupted: run the same command again to resume\n";
    throw std::runtime_error("interrupted by signal; finished results are kept");
  }
  if (t.unfinished_failures() > 0)
    throw std::runtime_error(fmt::format(
        "{} API errors and {} setup errors: those pairs are not final; run the same command "
        "to ask them again",
        t.api_errors, t.setup_errors));
}

}  // namespace

void add_run_command(CLI::App& app, GlobalOptions& g) {
  auto f = std::make_shared<RunFlags>();
  CLI::App* cmd = app.add_subcommand(
      "run",
      "Run the benchmark: VLM methods against an OpenAI-compatible endpoint and/or offline "
      "predictors; results.jsonl is appended durably and a re-run resumes");
  cmd->option_defaults()->always_capture_default();
  EndpointOptions& e = f->endpoint;
  cmd->add_option("--config", f->config_file,
                  "TOML file whose keys are these flags' long names (flags override it); "
                  "[prices.\"MODEL\"] input_per_mtok/output_per_mtok give costs")
      ->check(CLI::ExistingFile);
  cmd->add_option("--method", f->methods, [] {
    std::string names, summaries;
    for (const MethodSpec& m : method_registry()) {
      names += m.name + ", ";
      summaries += "\n  " + m.name + ": " + m.summary;
    }
    return "Comma list of methods (" + names +
           "all) and/or offline predictors (complete, chain, star, ...); default: the offline "
           "predictors. The methods retrieve:" +
           summaries;
  }());
  cmd->add_option("--items", f->items,
                  "Comma list of Category/name items and/or whole categories (Chair,Table), or "
                  "all");
  cmd->add_option("--limit", f->limit,
                  "Only the first N of the selected items, in dataset order (0: all)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--k", f->ks,
                  joined_names([](const MethodSpec& m) { return m.takes_k; }, " and ") +
                      ": comma list of k (retrieved examples)");
  cmd->add_option("--retrieval", f->retrieval,
                  joined_names([](const MethodSpec& m) { return m.takes_scope; }, " and ") +
                      ": comma list of within, cross");
  cmd->add_option("--shard", f->shard, "Run only shard i of n (0-based), e.g. 0/4")
      ->type_name("i/n");
  cmd->add_flag("--no-prepare", f->no_prepare,
                "With no endpoint and no --method: skip rendering manual pages and overviews");
  cmd->add_option("--out", f->out, "Results dir (results.jsonl, tables.md, summary.json)");
  cmd->add_option("--progress", f->progress, "auto (bar on a terminal), bar or plain")
      ->check(CLI::IsMember({"auto", "bar", "plain"}));
  cmd->add_option(
      "--prompts", f->prompts,
      "Prompt templates dir (default: $RAR_PROMPTS_DIR, else prompts/ beside the binary or in "
      "../share/rar-eval/, else the source tree's)");
  add_endpoint_options(*cmd, e);  // the endpoint flags `sim --closed-loop` takes too
  cmd->add_option("--seed", f->seed, "Sampling seed sent to the server (-1: none)");
  cmd->add_flag("--no-json-schema", f->no_json_schema,
                "Do not send the JSON-schema response_format (for servers that reject it)");
  cmd->add_option("--max-consecutive-errors", f->max_consecutive_errors,
                  "Stop the run (keeping what is done) after this many pairs in a row end in "
                  "an API error; 0: never")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--cache", f->cache, "Response cache file (default: <work>/vlm-cache.sqlite)");
  cmd->add_flag("--no-cache", f->no_cache, "Neither read nor write the response cache");
  cmd->add_flag("--refresh", f->refresh, "Ask the model again and overwrite cached answers");
  cmd->add_option("--dpi", f->dpi, "Manual page rendering resolution");
  cmd->add_option("--rag-retriever", f->rag_retriever,
                  [] {
                    std::string help = "rag-images retriever:";
                    for (const RetrieverSpec& r : retriever_registry())
                      if (r.examples) help += " " + r.name + " (" + r.summary + ")";
                    return help;
                  }())
      ->check(CLI::IsMember(retriever_names(/*examples_only=*/true)));
  cmd->add_option("--rag-query", f->rag_query, "rag-images query: text (CLIP) or overview image")
      ->check(CLI::IsMember({"text", "overview"}));
  cmd->add_option("--clip-model", f->clip_model,
                  "CLIP TorchScript checkpoint (tools/fetch-clip.sh)");
  cmd->add_option("--clip-vocab", f->clip_vocab, "CLIP BPE vocabulary");
  cmd->callback([cmd, f, &g] { run_command(*cmd, *f, g); });

  auto inputs = std::make_shared<std::vector<fs::path>>();
  auto merge_out = std::make_shared<fs::path>("rar-results");
  CLI::App* merge = app.add_subcommand(
      "merge", "Join the results of shards (dirs or results.jsonl files) into one results dir");
  merge->add_option("inputs", *inputs, "Shard results dirs or files")
      ->required()
      ->check(CLI::ExistingPath);
  merge->add_option("--out", *merge_out, "Merged results dir")->capture_default_str();
  merge->callback([inputs, merge_out, &g] {
    Dataset ds = Dataset::load(data_dir(g));
    int n = merge_results(*inputs, *merge_out, ds);
    std::cout << read_file(*merge_out / "tables.md");
    std::cout << "merged " << n << " item lines from " << inputs->size() << " inputs into "
              << (*merge_out / "results.jsonl").string() << "\n";
  });
}

}  // namespace rar::cli
