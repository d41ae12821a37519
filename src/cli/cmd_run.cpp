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

// --config, then every setting of the table (rar/run_settings.hpp).
struct RunFlags {
  fs::path config_file;
  RunSettings s;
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
  const RunSettings& s = f.s;
  EndpointOptions endpoint = run_endpoint(s);

  Dataset ds = Dataset::load(data_dir(g));
  const std::vector<const Item*> items =
      run_items(ds, s.items, s.limit, s.shard ? s.shard->index : 0, s.shard ? s.shard->count : 0);
  if (s.shard) spdlog::info("shard {}/{}: {} items", s.shard->index, s.shard->count, items.size());

  const bool have_endpoint = !endpoint.base_url.empty();
  std::vector<std::string> names = s.methods;
  if (names.empty()) names = predictor_names();
  std::vector<RetrievalScope> scopes;
  std::vector<RunConfig> configs;
  try {
    for (const std::string& sc : s.retrieval) scopes.push_back(parse_retrieval_scope(sc));
    configs = expand_run_configs(names, s.ks, scopes);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError(e.what());
  }
  bool needs_vlm = false;
  for (const RunConfig& c : configs) needs_vlm |= c.needs_endpoint();
  if (needs_vlm && (!have_endpoint || endpoint.model.empty()))
    throw CLI::ValidationError(
        "the VLM methods need an endpoint: --base-url URL and --model NAME (API key from the "
        "variable named by --api-key-env, default OPENAI_API_KEY)");

  std::optional<PromptSet> prompts;
  MaterialOptions mo = run_materials(s, g.work);
  if (needs_vlm) {
    prompts = PromptSet::load(s.prompts.empty() ? PromptSet::default_dir() : s.prompts);
    mo.clip_query_template = prompts->text("clip_query");  // follows --prompts
    // Every template filled once for the first item: a broken one is a usage error now,
    // not a setup_error on every pair.
    try {
      if (!items.empty()) check_prompt_templates(ds, configs, *prompts, *items.front(), mo);
    } catch (const SetupError& e) {
      throw CLI::ValidationError(e.what());
    }
  }

  // One run per --out at a time, held to the end (tables included): a second one would
  // ask, and bill, every pair again. Taken before the pre-flight so it is refused at once.
  const DirLock out_lock(s.out, "this run");
  if (s.methods.empty()) {
    // The main job with no model: the assets a VLM run would send are prepared too, so the
    // work dir is ready for one (a failed item is reported there and does not stop the run).
    if (!have_endpoint && !s.no_prepare) {
      std::string ids;
      for (const std::string& id : s.items) ids += (ids.empty() ? "" : ",") + id;
      prepare_assets(g, ids);
    }
    if (!have_endpoint)
      std::cout << "No VLM endpoint configured: running the offline predictors only. The "
                   "methods "
                << joined_names([](const MethodSpec&) { return true; }, " and ")
                << " need one: --base-url URL --model NAME [--api-key-env VAR] (or "
                   "base-url/model in a --config TOML file), e.g. --base-url "
                   "https://api.openai.com/v1 --model gpt-4o\n";
  }

  std::unique_ptr<VlmClient> client;
  std::unique_ptr<MaterialSource> materials;
  std::string fingerprint;
  std::map<std::string, ConfigSettings> config_settings;
  if (needs_vlm) {
    CacheOptions cache;
    cache.path = s.cache.empty() ? g.work / "vlm-cache.sqlite" : s.cache;
    cache.mode = s.no_cache ? CacheMode::kOff : s.refresh ? CacheMode::kRefresh : CacheMode::kUse;
    try {
      client = std::make_unique<VlmClient>(endpoint, cache, g.work);
    } catch (const std::invalid_argument& e) {
      throw CLI::ValidationError(e.what());
    }
    materials = make_stage_materials(ds, mo);
    try {
      preflight(*client, *materials, configs, g.quiet,
                /*check_endpoint=*/s.batch_export.empty() && s.batch_import.empty());
    } catch (const SetupError& e) {  // a flag to change: a usage error
      throw CLI::ValidationError(e.what());
    }
    fingerprint = run_fingerprint(endpoint, mo, configs, prompts->legacy_digest()).hex();
    config_settings = config_fingerprints(endpoint, mo, configs, *prompts);
  }

  RunnerOptions ro;
  ro.work_dir = g.work;
  ro.out_dir = s.out;
  ro.workers = static_cast<unsigned>(std::max(1, endpoint.concurrency));
  ro.effective_config = run_settings_json(f.s);
  ro.effective_config["data"] = data_dir(g).string();
  ro.effective_config["work"] = g.work.string();
  ro.fingerprint = fingerprint;
  ro.config_settings = config_settings;
  ro.quiet = g.quiet;
  ro.max_consecutive_api_errors = s.max_consecutive_errors;
  ro.progress_bar = s.progress == "bar" || (s.progress == "auto" && ::isatty(STDERR_FILENO));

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
    if (s.batch_mode() && client) {
      t = run_batch(ds, ro, *client, materials.get(), &*prompts, configs, items, stop,
                    run_batch_options(s));
    } else {
      Runner runner(ds, ro, client.get(), materials.get(), prompts ? &*prompts : nullptr);
      t = runner.run(configs, items, stop);
    }
  } catch (...) {
    end_watcher();
    throw;
  }
  end_watcher();

  ResultsFile results = read_results(s.out / "results.jsonl");
  std::vector<std::string> ids;
  for (const RunConfig& c : configs) ids.push_back(c.id());
  write_tables(s.out, results, ids, items);
  std::cout << read_file(s.out / "tables.md");
  print_run_summary(t, s.out);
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
