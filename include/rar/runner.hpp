// The benchmark runner behind `rar-eval run` and `rar-eval merge`.
//
// A run is a set of run configs (a VLM method with its k / retrieval scope, or an offline
// predictor) times a list of items. Each finished (config, item) is one line of
// <out>/results.jsonl (docs/FORMATS.md), appended and fsynced as soon as it is known, so a
// crash loses at most what was in flight and a re-run resumes: pairs with a final status
// are not asked again, the others are (see is_final_status). Every invocation first
// appends a "run" line holding its effective configuration.
// Tables are computed from the results file alone, in dataset order, so the same answers
// give byte-identical tables however the run was interrupted, resumed or sharded.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/methods.hpp"
#include "rar/predictors.hpp"
#include "rar/progress.hpp"
#include "rar/results.hpp"
#include "rar/vlm.hpp"

namespace rar {

// The identity of a run's answers as fingerprinted before fingerprints were per config:
// every setting that shapes a request, over all configs, with the wording of every
// template of the five original methods. Still written in the run line ("fingerprint")
// and compared with run lines that hold nothing else (results files written before
// per-config fingerprints), so that those resume.
struct RunFingerprint {
  std::string model;
  double temperature = 0, top_p = 1;
  int max_tokens = 0;
  std::optional<long> seed;
  bool json_schema = true;
  ImageOptions images;
  int dpi = 0;
  std::string rag_retriever, rag_query;
  std::string clip_model;      // the checkpoint file's path, when rag-images uses CLIP
  std::string prompts_digest;  // PromptSet::legacy_digest()
  std::string hex() const;     // SHA-256 of all of the above
};

// One run config as the flags name it: a method of the registry with its parameters, or
// an offline predictor (method.method = the predictor's name). Which one follows from the
// name.
struct RunConfig {
  MethodConfig method;
  bool needs_endpoint() const { return is_method(method.method); }  // a VLM method
  std::string id() const { return needs_endpoint() ? method.id() : method.method; }
};

// Every combination of methods x k x scopes, k multiplying only the methods that take it
// and scope only those that take a scope (MethodSpec::takes_k, takes_scope), in the order
// given. `names` may hold VLM methods, offline predictors and "all" (every method of
// rar::method_registry()).
// With `tasks` (task_registry() names), every VLM method config once per task, task by
// task in the order given; offline predictors answer connections and come once.
// Throws std::invalid_argument naming an unknown method or task (and listing the valid).
std::vector<RunConfig> expand_run_configs(const std::vector<std::string>& names,
                                          const std::vector<int>& ks,
                                          const std::vector<RetrievalScope>& scopes,
                                          const std::vector<std::string>& tasks = {
                                              kConnectionsTask});

// Items of shard `index` of `count` (0-based): every count-th item of the list from
// `index`, so the shards partition the list and do not depend on timing.
std::vector<const Item*> shard_items(const std::vector<const Item*>& items, int index, int count);
// The items a run works on: `ids` (Category/name ids and categories, or "all") in dataset
// order, the first `limit` of them (0: all), then shard `index` of `count` when count > 0.
// `run` chooses its items so, and `merge --allow-partial` the items of a missing shard.
std::vector<const Item*> run_items(const Dataset& dataset, const std::vector<std::string>& ids,
                                   long limit, int shard_index = 0, int shard_count = 0);
// Parses "i/n" (0 <= i < n); throws std::invalid_argument.
std::pair<int, int> parse_shard(const std::string& spec);

// Where the runner's material comes from: page images and overviews rendered by the assets
// stage (cached in the work dir), the target's own manual found by BM25 and k similar items
// found by the retrieval stage's FAISS retriever ("clip", or the weights-free "thumbnail").
struct MaterialOptions {
  std::filesystem::path work_dir = "rar-work";
  int dpi = 100;  // page rendering
  // Page-rendering threads shared by every caller of the source (the runner's workers
  // render from inside their pool): each render takes those free, at least one, so that
  // N workers do not nest N times this. 0 = hardware concurrency.
  unsigned render_workers = 0;
  std::string rag_retriever = "clip";            // "clip" | "thumbnail"
  std::string rag_query = "text";                // "text" (CLIP only) | "overview"
  std::filesystem::path clip_model, clip_vocab;  // empty = the retrieval stage's defaults
  // The CLIP text query's template (PromptSet's clip_query, from --prompts); empty = the
  // retrieval stage's default file.
  std::string clip_query_template;
};

struct RunSettings;  // rar/run_settings.hpp
// The material options of a run's settings (--dpi, --rag-retriever, --rag-query, the CLIP
// files) with its work dir.
MaterialOptions run_materials(const RunSettings& settings, const std::filesystem::path& work_dir);

// The legacy fingerprint of a run of `configs` with these settings (the example
// retriever only counts when a config retrieves examples).
RunFingerprint run_fingerprint(const EndpointOptions& endpoint, const MaterialOptions& materials,
                               const std::vector<RunConfig>& configs,
                               const std::string& prompts_digest);

// The identity of one config's answers: every setting that shapes its requests, by name
// (model and sampling, image encoding, page dpi, the digest of the templates it renders,
// and its example retriever when it has one). Two invocations may append to one results
// file only when every config they share has the same settings; a config of one that the
// other does not run does not matter, so adding a method or editing a template another
// config renders leaves a results dir resumable.
using ConfigSettings = nlohmann::json;  // {setting name: value}
std::map<std::string, ConfigSettings> config_fingerprints(const EndpointOptions& endpoint,
                                                          const MaterialOptions& materials,
                                                          const std::vector<RunConfig>& configs,
                                                          const PromptSet& prompts);
// The SHA-256 of one config's settings.
std::string settings_hex(const ConfigSettings& settings);

// Throws rar::DataError when `earlier` (a run line of `file`) was written with other
// settings than `now` for a config both have, naming the config and each setting that
// changed, or, for a run line with only a legacy fingerprint, when it differs from
// `now_legacy` (unless either is empty: an offline run). `advice` ends the message.
void check_resumable(
    const RunRecord& earlier, const std::string& file,
    const std::map<std::string, ConfigSettings>& now, const std::string& now_legacy,
    const std::string& advice = "resume with the same settings or choose another --out");

// Pre-flight, before the first request and before the results file is touched: the
// endpoint answers (VlmClient::check_endpoint: GET /models, else a one-token completion),
// then every VLM config gets ready what it needs (MaterialSource::prepare: retrievers
// built, CLIP weights loaded). Fails in seconds: std::runtime_error for an endpoint that
// does not answer, SetupError (naming the config and the flag) for a config that cannot
// run.
// With check_endpoint false (--batch-export, --batch-import: no endpoint is asked) only the
// configs are made ready.
void preflight(VlmClient& client, MaterialSource& materials, const std::vector<RunConfig>& configs,
               bool quiet, bool check_endpoint = true);

// The MaterialSource of the assets and retrieval stages. Renders lazily, once per item,
// thread-safe.
std::unique_ptr<MaterialSource> make_stage_materials(const Dataset& dataset,
                                                     const MaterialOptions& options);

struct RunnerOptions {
  std::filesystem::path out_dir;    // results.jsonl and the tables go here
  std::filesystem::path work_dir;   // offline predictors cache their mesh work here
  unsigned workers = 8;             // items worked on at once
  nlohmann::json effective_config;  // stored in the run line
  // Checked against earlier run lines in the same file (check_resumable): resuming a
  // config with other settings would mix answers.
  std::map<std::string, ConfigSettings> config_settings;  // config id -> its settings
  std::string fingerprint;                                // the legacy run fingerprint
  ProgressStyle progress = ProgressStyle::kLines;         // rar::progress_style(--progress, quiet)
  bool quiet = false;
  // The circuit breaker: this many pairs in a row ending in api_error stop the run (what
  // is done is kept; a re-run resumes). 0 = never stop.
  int max_consecutive_api_errors = 5;
  // --samples: each VLM (config, item) is asked this many times, samples 0..samples-1
  // (an offline predictor is deterministic: sample 0 only).
  int samples = 1;
  double max_cost_usd = 0;  // the client's cost cap, recorded in run_end when it stops the run
};

// What one invocation did. Token and cost figures have one basis each (docs/VLM.md):
// "billed" counts the answers this invocation got from the server (what it was charged
// for); cache hits are counted apart, at list price, and were not charged now.
struct RunTotals {
  int planned = 0;  // (config, item) pairs in this invocation
  int resumed = 0;  // already final in the results file, not asked again
  int done = 0;     // written now
  int ok = 0, parse_errors = 0, truncated = 0, api_errors = 0, setup_errors = 0, skipped = 0;
  int billed_answers = 0;        // answers from the server now (not the cache)
  int billed_batch_answers = 0;  // of them, answers of a batch (priced at batch prices)
  long billed_prompt_tokens = 0, billed_cached_prompt_tokens = 0, billed_completion_tokens = 0;
  double billed_cost_usd = 0;        // at list price; only models in the price table
  long billed_reasoning_tokens = 0;  // of billed_completion_tokens, spent reasoning
  int cache_hits = 0;
  double cache_hits_cost_usd = 0;   // list price of the cache hits, not charged now
  std::vector<double> latencies_s;  // model latency of each billed answer
  double wall_s = 0;                // this invocation's run loop
  bool interrupted = false;         // a signal, or the circuit breaker
  std::string breaker;              // why the circuit breaker stopped the run; empty if not
  double cost_cap_usd = 0;          // > 0: the cost cap (--max-cost) stopped the run
  std::optional<RateReport> rate;   // the client's rate limiting, when it asked a model
  // Pairs that asking again can change (api_error, setup_error): a run with any is not a
  // success.
  int unfinished_failures() const { return api_errors + setup_errors; }
};

// The cost estimate of a run before its first request (docs/VLM.md "Cost estimate and
// cap"): every VLM pair not final in `existing`, its request built as it will be sent and
// estimated by VlmClient::estimate; the answer expected as long as the item's true
// connections written as the prompt asks (expected_answer_tokens). Priced by the client's
// price table at list and batch price. With --samples N (`samples`) each pair counts once
// for each of its samples not yet finished.
struct RunEstimate {
  RequestEstimate tokens;
  int unbuilt = 0;  // requests that could not be built (missing material): not counted
  std::optional<double> list_usd, batch_usd;  // none: no price for the model
  std::optional<double> list_max_usd;         // every answer at --max-tokens
  std::string text() const;                   // the line the run prints
};
long expected_answer_tokens(const Item& item);
RunEstimate estimate_run(VlmClient& client, MaterialSource& materials, const PromptSet& prompts,
                         const std::vector<RunConfig>& configs,
                         const std::vector<const Item*>& items, const ResultsFile& existing,
                         unsigned workers = 1, int samples = 1);

// The q-quantile (0..1) of `values` by linear interpolation; 0 when empty.
double quantile(std::vector<double> values, double q);

// The last lines of `rar-eval run`: what this invocation did (statuses, what it was billed,
// its cache hits, model latency p50/p95, wall time), one basis per figure.
std::string run_summary_text(const RunTotals& totals);

// What the runner runs over items, as inspect_ai's solvers and lm-eval's tasks: a VLM method
// config (build the request, ask the model, parse) or an offline predictor. The runner
// only writes, counts and resumes what solvers return.
class Solver {
 public:
  virtual ~Solver() = default;
  // The config id in results and tables: "rag-images/k=3/within", "chain".
  virtual std::string id() const = 0;
  // Solves one item: its results line, with the status, reason, prediction and what was
  // asked and answered. Never throws for one item's failure: it is the line's status. None
  // when the run is being stopped and the answer was cancelled (a line not to write).
  // Thread-safe.
  virtual std::optional<ResultLine> solve(const Item& item) const = 0;
  // Whether repeated samples (run --samples) ask it again: a VLM method does, an offline
  // predictor (deterministic) answers sample 0 only.
  virtual bool sampled() const { return false; }
  // Sample `sample` of one item: as solve(item), the request marked with the sample index
  // (ChatRequest::sample: its cache key, seed + sample), on a line with that index.
  virtual std::optional<ResultLine> solve_sample(const Item& item, int sample) const {
    return sample == 0 ? solve(item) : std::nullopt;
  }
};

// What solvers are made from. `client`, `materials` and `prompts` may be null when no
// config needs an endpoint.
struct SolverContext {
  const Dataset& dataset;
  VlmClient* client = nullptr;
  MaterialSource* materials = nullptr;
  const PromptSet* prompts = nullptr;
  std::filesystem::path work_dir;  // offline predictors cache their mesh work here
};

// The solver of `config`: a method of the registry, or an offline predictor (made once
// here, so that per-item work such as shape-prior's training is shared by every item).
std::unique_ptr<Solver> make_solver(const RunConfig& config, const SolverContext& context);

class Runner {
 public:
  // `client`, `materials` and `prompts` may be null when no config needs an endpoint.
  Runner(const Dataset& dataset, RunnerOptions options, VlmClient* client,
         MaterialSource* materials, const PromptSet* prompts);

  // Runs every (config, item) pair without a final status. Returns early, with everything
  // finished so far written, when `stop` turns true or the circuit breaker trips. Throws
  // rar::DataError when the results file was written with another fingerprint.
  RunTotals run(const std::vector<RunConfig>& configs, const std::vector<const Item*>& items,
                const std::atomic<bool>& stop);

 private:
  const Dataset& dataset_;
  RunnerOptions options_;
  VlmClient* client_;
  MaterialSource* materials_;
  const PromptSet* prompts_;
};

// A run through the Batch API (`run --batch`, docs/VLM.md "Batch runs"). The pairs are
// solved twice by the same solvers: first with the client in batch mode, which answers
// cache hits (written at once) and defers every other request; the deferred requests are
// written as Batch API JSONL (custom_id = request hash), split by max_lines / max_bytes,
// uploaded, submitted and polled, their output and error files joined on custom_id; then
// every pair is solved again with those answers, so that a batch answer takes the same
// parse, cache, results line and scoring as a direct one. Every step is recorded in the
// journal <out>/batch-journal.jsonl, fsynced before the step's request is sent, so a run
// killed at any point and started again re-attaches to its batches and never submits a
// request a live or completed batch holds.
struct BatchOptions {
  std::size_t max_lines = 50000;          // lines per input file
  std::uint64_t max_bytes = 200'000'000;  // bytes per input file
  double poll_initial_s = 10, poll_max_s = 300;
  int max_rounds = 3;   // submissions, counting those of what expired or went unanswered
  bool cancel = false;  // cancel the journal's live batches, then stop
  std::filesystem::path export_file;  // write the deferred requests here, send nothing
  std::filesystem::path import_file;  // answers from this output file, send nothing
};
// The batch options of a run's settings.
BatchOptions run_batch_options(const RunSettings& settings);

// The batch run of `configs` x `items` (see BatchOptions). Returns the totals of both
// passes; `interrupted` when `stop` turned true (batches keep running at the server and
// the message says how to resume or cancel). Throws std::runtime_error when the API
// refuses an upload or a batch outright.
RunTotals run_batch(const Dataset& dataset, const RunnerOptions& options, VlmClient& client,
                    MaterialSource* materials, const PromptSet* prompts,
                    const std::vector<RunConfig>& configs, const std::vector<const Item*>& items,
                    const std::atomic<bool>& stop, const BatchOptions& batch);

// The answers of a Batch API (or vLLM run-batch) output or error file, by custom_id:
// lines {"custom_id", "response": {"status_code", "body"}, "error"}. An error of code
// batch_expired or batch_cancelled is no answer (left out, to be asked again). Throws
// rar::DataError naming the file, line and field of a malformed line.
std::map<std::string, BatchAnswer> read_batch_answers(const std::string& text,
                                                      const std::string& source,
                                                      const std::string& batch_id);

// Tables (Markdown) for `configs` over `items` from the results: the foundation's results
// tables plus parse strategies, statuses, tokens and cost. Pure function of its inputs.
std::string results_tables_markdown(const ResultsFile& results,
                                    const std::vector<std::string>& config_ids,
                                    const std::vector<const Item*>& items);

// Writes <out>/tables.md, tables.csv and summary.json for `configs` over `items`;
// summary.json names `missing_shards` when a partial merge has some.
void write_tables(const std::filesystem::path& out_dir, const ResultsFile& results,
                  const std::vector<std::string>& config_ids, const std::vector<const Item*>& items,
                  const std::vector<std::string>& missing_shards = {});

// What the inputs of a merge say of their shards: the split (0 when no input was run with
// --shard), the indices absent, and a run line to rebuild a shard's item selection from.
// `rar-eval run` as one call, from `settings` merged with any --config file and checked
// (check_run_settings): the items and configs it asks for, every prompt template filled
// once for the first item, the lock of the results dir, the main job's assets when there
// is no model (prepare_assets), the pre-flight, every pair under SIGINT/SIGTERM (a clean
// stop: nothing new is taken, requests in flight are cancelled, what is done is kept),
// and the tables (write_tables). Throws SettingError for what a flag must change (a usage
// error) before anything is written.
struct BenchmarkContext {
  std::filesystem::path data_dir;  // recorded in the run line
  std::filesystem::path work_dir;
  bool quiet = false;
};
RunTotals run_benchmark(const RunSettings& settings, const Dataset& dataset,
                        const BenchmarkContext& context);

// The run's exit policy: throws std::runtime_error (exit 1) when the circuit breaker
// stopped it, a signal interrupted it, or pairs remain that asking again can change
// (api_error, setup_error); each message says how to resume.
void check_run_complete(const RunTotals& totals);

struct MergeShards {
  int count = 0;
  std::vector<int> missing;
  std::optional<RunRecord> template_run;
};
// Throws std::invalid_argument naming the files when the inputs cannot be one run's
// shards: a shard given by two inputs, shards of different splits, or a sharded input
// beside an unsharded one. An input may hold several shards (an earlier merge's output).
MergeShards check_shards(const std::vector<std::pair<std::filesystem::path, ResultsFile>>& inputs);

// Joins shard results files into <out>/results.jsonl (finished lines preferred over
// api_error ones, sorted by config then dataset order) and writes its tables. Returns the
// number of item lines written. Throws rar::DataError when shards disagree on settings,
// std::invalid_argument when they are not one run's shards (check_shards) or a shard is
// missing, unless `allow_partial`: then the missing shards' items are in the tables as
// missing and summary.json's "missing_shards" names the shards.
int merge_results(const std::vector<std::filesystem::path>& inputs,
                  const std::filesystem::path& out_dir, const Dataset& dataset,
                  bool allow_partial = false);

}  // namespace rar
