// run_benchmark: `rar-eval run` from its checked settings to its tables — the plan, the
// lock, the main job's assets, the pre-flight, the run under a stop signal, the tables.
#include <fmt/format.h>
#include <malloc.h>
#include <signal.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <mutex>
#include <thread>

#include "rar/assets.hpp"
#include "rar/dir_lock.hpp"
#include "rar/log.hpp"
#include "rar/retrieval.hpp"
#include "rar/run_settings.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;

// Set by SIGINT/SIGTERM; a lock-free atomic is safe to store from a signal handler.
std::atomic<bool> g_stop_requested{false};
static_assert(std::atomic<bool>::is_always_lock_free);

extern "C" void on_stop_signal(int) { g_stop_requested.store(true); }

// While alive, SIGINT/SIGTERM stop the run: `stop` is set (no new item is taken) and the
// client's requests in flight are cancelled. A signal handler may only set a flag; this
// thread turns it into the cancellation. It polls every 50 ms and wakes at once when the
// run ends, so it never delays the exit.
class StopOnSignal {
 public:
  StopOnSignal(std::atomic<bool>& stop, VlmClient* client) {
    struct sigaction sa {};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    watcher_ = std::thread([this, &stop, client] {
      std::unique_lock lock(mu_);
      while (!cv_.wait_for(lock, std::chrono::milliseconds(50), [&] { return finished_; })) {
        if (g_stop_requested && !stop) {
          rar::log::warn("stopping: finishing nothing new, keeping every result written so far");
          stop = true;
          if (client) client->cancel();
        }
      }
    });
  }
  ~StopOnSignal() {
    {
      std::lock_guard lock(mu_);
      finished_ = true;
    }
    cv_.notify_all();
    watcher_.join();
  }
  StopOnSignal(const StopOnSignal&) = delete;
  StopOnSignal& operator=(const StopOnSignal&) = delete;

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool finished_ = false;
  std::thread watcher_;
};

// The registry's method names: "a, b and c".
std::string all_method_names() {
  std::string out;
  const auto& registry = method_registry();
  for (std::size_t i = 0; i < registry.size(); ++i)
    out += (i == 0 ? "" : i + 1 == registry.size() ? " and " : ", ") + registry[i].name;
  return out;
}

// What the run's settings ask for, decided before anything is written; a SettingError
// for what a flag must change.
struct RunPlan {
  std::vector<const Item*> items;
  std::vector<RunConfig> configs;
  EndpointOptions endpoint;
  MaterialOptions materials;
  std::optional<PromptSet> prompts;  // when a config asks a model
  bool needs_vlm = false;
  bool have_endpoint = false;
};

RunPlan plan_run(const RunSettings& s, const Dataset& ds, const BenchmarkContext& ctx) {
  RunPlan p;
  p.endpoint = run_endpoint(s);
  p.items =
      run_items(ds, s.items, s.limit, s.shard ? s.shard->index : 0, s.shard ? s.shard->count : 0);
  if (s.shard)
    rar::log::info("shard {}/{}: {} items", s.shard->index, s.shard->count, p.items.size());
  p.have_endpoint = !p.endpoint.base_url.empty();
  const std::vector<std::string> names = s.methods.empty() ? predictor_names() : s.methods;
  try {
    std::vector<RetrievalScope> scopes;
    for (const std::string& sc : s.retrieval) scopes.push_back(parse_retrieval_scope(sc));
    p.configs = expand_run_configs(names, s.ks, scopes, s.tasks);
  } catch (const std::invalid_argument& e) {
    throw SettingError(e.what());
  }
  for (const RunConfig& c : p.configs) p.needs_vlm |= c.needs_endpoint();
  if (p.needs_vlm && (!p.have_endpoint || p.endpoint.model.empty()))
    throw SettingError(
        "the VLM methods need an endpoint: --base-url URL and --model NAME (API key from the "
        "variable named by --api-key-env, default OPENAI_API_KEY)");
  p.materials = run_materials(s, ctx.work_dir);
  if (p.needs_vlm) {
    p.prompts = PromptSet::load(s.prompts.empty() ? PromptSet::default_dir() : s.prompts);
    p.materials.clip_query_template = p.prompts->text("clip_query");  // follows --prompts
    // Every template filled once for the first item: a broken one is a usage error now,
    // not a setup_error on every pair.
    try {
      if (!p.items.empty())
        check_prompt_templates(ds, p.configs, *p.prompts, *p.items.front(), p.materials);
    } catch (const SetupError& e) {
      throw SettingError(e.what());
    }
  }
  return p;
}

// The main job with no model: the assets a VLM run would send are prepared too, so the
// work dir is ready for one (a failed item is reported there and does not stop the run).
void prepare_main_job(const RunSettings& s, const RunPlan& p, const Dataset& ds,
                      const BenchmarkContext& ctx) {
  if (!s.methods.empty() || p.have_endpoint) return;
  if (!s.no_prepare) {
    PrepareOptions po;
    po.progress = s.progress;
    po.quiet = ctx.quiet;
    std::string ids;  // empty: all items, as --items gives them
    for (const std::string& id : s.items) ids += (ids.empty() ? "" : ",") + id;
    const PrepareSummary summary = prepare_assets(ds.select(ids), ctx.work_dir, po);
    for (const auto& line : summary.lines) rar::log::info("prepare: {}", line);
  }
  rar::log::info(
      "No VLM endpoint configured: running the offline predictors only. The methods {} need "
      "one: --base-url URL --model NAME [--api-key-env VAR] (or base-url/model in a --config "
      "TOML file), e.g. --base-url https://api.openai.com/v1 --model gpt-4o",
      all_method_names());
}

// glibc gives threads that allocate at the same time arenas of their own (up to 8 per
// core), each keeping what its threads freed: with 256 requests in flight that was about
// 50 MB of the run's peak RSS (docs/PERFORMANCE.md, "Rate limits and memory"). With many
// workers, two arenas, unless the user set MALLOC_ARENA_MAX. Before the workers start.
void limit_malloc_arenas(unsigned workers) {
  if (workers < 64 || std::getenv("MALLOC_ARENA_MAX")) return;
  mallopt(M_ARENA_MAX, 2);
}

}  // namespace

RunTotals run_benchmark(const RunSettings& s, const Dataset& ds, const BenchmarkContext& ctx) {
  RunPlan plan = plan_run(s, ds, ctx);
  // One run per --out at a time, held to the end (tables included): a second one would
  // ask, and bill, every pair again. Taken before the pre-flight so it is refused at once.
  const DirLock out_lock(s.out, "this run");
  prepare_main_job(s, plan, ds, ctx);

  std::unique_ptr<VlmClient> client;
  std::unique_ptr<MaterialSource> materials;
  RunnerOptions ro;
  if (plan.needs_vlm) {
    CacheOptions cache;
    cache.path = s.cache.empty() ? ctx.work_dir / "vlm-cache.sqlite" : s.cache;
    cache.mode = s.no_cache ? CacheMode::kOff : s.refresh ? CacheMode::kRefresh : CacheMode::kUse;
    try {
      client = std::make_unique<VlmClient>(plan.endpoint, cache, ctx.work_dir);
    } catch (const std::invalid_argument& e) {
      throw SettingError(e.what());
    }
    materials = make_stage_materials(ds, plan.materials);
    try {
      // An exported or imported batch sends nothing to an endpoint.
      preflight(*client, *materials, plan.configs, ctx.quiet,
                /*check_endpoint=*/s.batch_export.empty() && s.batch_import.empty());
    } catch (const SetupError& e) {  // a flag to change: a usage error
      throw SettingError(e.what());
    }
    // What the run will ask and cost, before the first request; over the cap, it does not
    // start (unless --yes).
    const ResultsFile existing = read_results(s.out / "results.jsonl");
    const RunEstimate estimate =
        estimate_run(*client, *materials, *plan.prompts,
                     s.batch_cancel ? std::vector<RunConfig>{} : plan.configs, plan.items, existing,
                     std::max(1u, std::thread::hardware_concurrency()), s.samples);
    if (!s.batch_cancel && (!ctx.quiet || s.max_cost > 0)) rar::log::info("{}", estimate.text());
    // The cap is on the whole run: what earlier invocations were billed counts.
    double billed_before = 0;
    for (const auto& [key, line] : existing.lines)
      if (line.answer && !line.answer->cached) billed_before += line.answer->cost_usd.value_or(0);
    for (const auto& [key, line] : existing.sample_lines)  // --samples: samples 1..N-1
      if (line.answer && !line.answer->cached) billed_before += line.answer->cost_usd.value_or(0);
    client->add_billed(billed_before);
    if (billed_before > 0 && s.max_cost > 0)
      rar::log::info("billed before (the answers in {}): ${:.4f} of --max-cost {}",
                     (s.out / "results.jsonl").string(), billed_before, s.max_cost);
    const double expected = billed_before + (s.batch_mode() ? estimate.batch_usd.value_or(0)
                                                            : estimate.list_usd.value_or(0));
    if (s.max_cost > 0 && expected > s.max_cost) {
      if (!s.yes)
        throw SettingError(fmt::format(
            "the estimated cost ${:.4f} (billed before and still to ask) is above --max-cost {}: "
            "nothing was sent; raise "
            "--max-cost, or pass --yes to start anyway (the run stops at the cap)",
            expected, s.max_cost));
      rar::log::warn(
          "the estimated cost ${:.4f} is above --max-cost {}; starting (--yes): the run "
          "stops when the answers billed reach the cap",
          expected, s.max_cost);
    }
    ro.max_cost_usd = s.max_cost;
    ro.fingerprint =
        run_fingerprint(plan.endpoint, plan.materials, plan.configs, plan.prompts->legacy_digest())
            .hex();
    ro.config_settings =
        config_fingerprints(plan.endpoint, plan.materials, plan.configs, *plan.prompts);
  }
  ro.work_dir = ctx.work_dir;
  ro.out_dir = s.out;
  // Adaptive: as many workers as the limit may reach; the client holds the rest waiting.
  ro.workers = static_cast<unsigned>(std::max(
      1, plan.endpoint.adaptive ? plan.endpoint.concurrency_max : plan.endpoint.concurrency));
  limit_malloc_arenas(ro.workers);
  RunSettings recorded = s;
  ro.effective_config = run_settings_json(recorded);
  ro.effective_config["data"] = ctx.data_dir.string();
  ro.effective_config["work"] = ctx.work_dir.string();
  ro.quiet = ctx.quiet;
  ro.max_consecutive_api_errors = s.max_consecutive_errors;
  ro.samples = s.samples;
  ro.progress = progress_style(s.progress, ctx.quiet);

  std::atomic<bool> stop{false};
  RunTotals totals;
  {
    const StopOnSignal watcher(stop, client.get());
    if (s.batch_mode() && client) {
      totals = run_batch(ds, ro, *client, materials.get(), &*plan.prompts, plan.configs, plan.items,
                         stop, run_batch_options(s));
    } else {
      Runner runner(ds, ro, client.get(), materials.get(), plan.prompts ? &*plan.prompts : nullptr);
      totals = runner.run(plan.configs, plan.items, stop);
    }
  }
  std::vector<std::string> ids;
  for (const RunConfig& c : plan.configs) ids.push_back(c.id());
  write_tables(s.out, read_results(s.out / "results.jsonl"), ids, plan.items);
  return totals;
}

void check_run_complete(const RunTotals& t) {
  if (t.cost_cap_usd > 0)
    throw std::runtime_error(fmt::format(
        "stopped at the cost cap: --max-cost {} reached (billed now ${:.4f}). Finished results "
        "are kept; run the same command with a higher --max-cost to resume",
        t.cost_cap_usd, t.billed_cost_usd));
  if (!t.breaker.empty())
    throw std::runtime_error("stopped: " + t.breaker +
                             ". Finished results are kept; fix the endpoint, then run the same "
                             "command to resume");
  if (t.interrupted)
    throw std::runtime_error(
        "interrupted by signal; finished results are kept: run the same command again to "
        "resume");
  if (t.unfinished_failures() > 0)
    throw std::runtime_error(fmt::format(
        "{} API errors and {} setup errors: those pairs are not final; run the same command "
        "to ask them again",
        t.api_errors, t.setup_errors));
}

}  // namespace rar
