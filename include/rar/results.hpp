// The results file of `rar-eval run` (<out>/results.jsonl, docs/FORMATS.md): one typed
// record per line and one reader, with one rule for which line of a (config, item) counts
// and one rule for what a line is scored as. Resume, merge, the run's tables, `report`,
// `score`, `view` and `sim --results` all read it through read_results and score it
// through scored_prediction, so they agree on every pair.
//
//   ResultsFile r = read_results("results/gpt4o");          // a dir, the file, or predictions
//   if (const ResultLine* l = r.find("full-manual", "Bench/applaro"))
//     Prediction p = scored_prediction(*l, item);            // validated, dropped counted
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <tuple>
#include <utility>
#include <vector>

#include "rar/metrics.hpp"

namespace rar {

// The newest line version this binary writes and reads. Older versions are read; a line of
// a newer version is a DataError naming it (a newer rar-eval wrote it).
inline constexpr int kResultsFormatVersion = 1;

// The status of an item line. Every status, with whether it is final and what it is
// scored as, is one row of status_rule() (docs/FORMATS.md, "Statuses"):
//   ok           an answer that parsed (or an offline prediction)      final, its entries
//   parse_error  a complete answer that holds no connection list       final, empty
//   skipped      the item lacks what the config needs                  final, empty
//   truncated    the answer was cut at --max-tokens                    asked again, the
//                complete entries it holds (never cached)
//   api_error    the server refused or did not answer, after retries   asked again, empty
//   setup_error  a local problem, not the item's fault                 asked again, empty
enum class Status { kOk, kParseError, kSkipped, kTruncated, kApiError, kSetupError };

struct StatusRule {
  Status status;
  const char* name;     // as written in results files: "parse_error"
  bool final;           // never asked again on resume
  bool scores_entries;  // scored on the line's (validated) entries; else as empty
};
// One row per status, in the order above.
const std::vector<StatusRule>& status_rules();
const StatusRule& status_rule(Status s);
const char* to_string(Status s);
// The status named `name`, or none.
std::optional<Status> parse_status(std::string_view name);
inline bool is_final(Status s) { return status_rule(s).final; }

// One entry of an item line's "retrieval_hits": an item the method's retriever found and
// what the retriever said of it.
struct RecordedHit {
  std::string item;  // Category/name
  // Higher is better: BM25 score, FAISS cosine similarity; none when the retriever gave
  // no finite number.
  std::optional<double> score;
  std::optional<double> distance;  // FAISS squared L2 between unit vectors; none for BM25
  std::string retriever;           // "bm25", "clip", "thumbnail"
};

// One part of a message as sent: text, or an image by the path of the file the client
// encoded.
struct PromptPart {
  std::string text;
  std::filesystem::path image;
  bool is_image() const { return !image.empty(); }
};
struct PromptMessage {
  std::string role;
  std::vector<PromptPart> parts;
};

// The sampling settings a request was sent with.
struct RequestParams {
  double temperature = 0;
  int max_tokens = 0;
  double top_p = 1;
  std::optional<long> seed;
  bool json_schema = true;
  bool stream = false;
  std::string reasoning_effort;  // --reasoning-effort; empty (and not written) when not sent
};

// What a method sent: present once its request was built.
struct RequestRecord {
  int images = 0;                      // overview + retrieved pages
  std::vector<std::string> retrieved;  // item ids whose material was included
  // The retriever's hits (lines written before the runner recorded them have none:
  // has_retrieval_hits is false).
  std::vector<RecordedHit> retrieval_hits;
  bool has_retrieval_hits = false;
  std::vector<PromptMessage> prompt;  // empty for lines written before it was recorded

  // Its fields, as a results line holds them (at the line's top level: "images",
  // "retrieved", "retrieval_hits", "prompt") and a sim episode log's question holds them
  // (under "request"): the one writer and reader of them. from_json gives none when
  // `fields` holds none of them, and throws rar::DataError naming `where` and the field.
  nlohmann::json to_json() const;
  static std::optional<RequestRecord> from_json(const nlohmann::json& fields,
                                                const std::string& where);
};

struct TokenUsage {
  long prompt_tokens = 0, cached_prompt_tokens = 0, completion_tokens = 0;
  // Of completion_tokens, those a reasoning model spent thinking
  // (completion_tokens_details.reasoning_tokens); written only when > 0.
  long reasoning_tokens = 0;
};

// What validation dropped from an answer's entries (parse_connections).
struct DroppedEntries {
  int out_of_range = 0, self_loops = 0, duplicates = 0, malformed = 0;
};

// What came back: present once the client was asked (an answer, or a failure after it).
struct AnswerRecord {
  std::string model;         // as requested
  std::string served_model;  // as the server answered ("" when unknown)
  std::string system_fingerprint;
  std::string request_hash;  // the response cache's key
  std::optional<RequestParams> params;
  TokenUsage usage;
  std::optional<double> cost_usd;  // list price; none when the model has no price
  double latency_s = 0, elapsed_s = 0;
  bool cached = false;  // answered from the response cache, not billed now
  // Answered (or failed) by a Batch API batch (run --batch, --batch-import): its id, or
  // "import:<file>" for an output file read by --batch-import.
  bool batch = false;
  std::string batch_id;
  int attempts = 0;
  std::string finish_reason;
  std::optional<std::string> raw_text;  // the answer as received (ok answers)
  std::optional<int> http_status;       // api_error lines
  std::string parse_strategy;           // "strict", ... ; empty when not parsed
  std::optional<DroppedEntries> dropped;
  std::optional<bool> partial;  // truncated lines: whether complete entries were salvaged

  // Its fields, as a results line holds them (at the line's top level: "model", "usage",
  // "cost_usd", "raw_text", "parse_strategy", ...) and a sim episode log's question holds
  // them (under "answer"): the one writer and reader of them. from_json gives none when
  // `fields` holds none of them, and throws rar::DataError naming `where` and the field.
  nlohmann::json to_json() const;
  static std::optional<AnswerRecord> from_json(const nlohmann::json& fields,
                                               const std::string& where);
};

// What validation found in a predicted assembly tree ("tree_check" of a tree line): the
// parts of [0, n) that are no leaf, those that are more than one leaf, the leaves outside
// [0, n) and the inner nodes without children. Reported, never repaired (rar::check_tree
// of rar/tree.hpp computes it).
struct TreeCheckRecord {
  std::vector<int> missing, repeated;
  std::vector<long> out_of_range;
  int empty_nodes = 0;
  bool valid() const {
    return missing.empty() && repeated.empty() && out_of_range.empty() && empty_nodes == 0;
  }
};

// The tasks a results line can answer: "connections" (which parts connect: "edges") and
// "tree" (the assembly tree: "tree"). The methods' task registry (rar/methods.hpp) says
// how each is asked and read.
inline constexpr const char* kConnectionsTask = "connections";
inline constexpr const char* kTreeTask = "tree";

// One {"type": "item"} line (or one line of a plain predictions file, read as an offline
// line), typed. The prediction is kept as recorded: what it is scored as is decided by
// scored_prediction alone.
struct ResultLine {
  int version = kResultsFormatVersion;
  std::string config;  // run config id: "zero-shot", "rag-images/k=3/within", "chain"
  std::string method;  // the method or offline predictor
  int k = 0;           // rag-images only (0 otherwise)
  std::string retrieval;
  std::string item;  // Category/name
  // Which repeated sample of (config, item) this is (run --samples N: 0..N-1). Sample 0
  // is written without the field, as before samples existed.
  int sample = 0;
  std::string category;  // as the runner wrote it; "" when absent
  int parts_ct = 0;      // as the runner wrote it; 0 when absent
  Status status = Status::kOk;
  std::string reason;
  bool offline = false;
  std::optional<RequestRecord> request;
  std::optional<AnswerRecord> answer;
  // The predicted pairs as recorded ("edges" of a results line, "connections" of a
  // predictions line): not validated; see scored_prediction.
  std::vector<std::pair<long, long>> entries;
  // The task the line answers: kConnectionsTask (written without a "task" field, as every
  // line before the tree task) or kTreeTask.
  std::string task = kConnectionsTask;
  // A tree line's predicted tree as recorded ("tree": the nested list, as compact JSON
  // text; none when nothing could be read), and what validation found in it
  // ("tree_check"). Not validated on reading: see scored_tree_text.
  std::optional<std::string> tree;
  std::optional<TreeCheckRecord> tree_check;
  // The metrics the writer computed ("metrics"), written for readers outside rar-eval;
  // never read back for scoring (every command rescores the entries).
  std::optional<ItemScore> score;
  // Where it was read ("file:line"); empty for a line made in memory.
  std::string where;
  // Fields this binary does not know, as a JSON object's text ("" when none): kept so a
  // merge does not lose them, never read.
  std::string extra;

  bool is_final() const { return rar::is_final(status); }
  bool is_tree() const { return task == kTreeTask; }

  // Reads an item line; throws rar::DataError naming `where`, the config, the item and the
  // field (a newer version, an unknown status, a mistyped field).
  static ResultLine from_json(const nlohmann::json& line, const std::string& where);
  nlohmann::json to_json() const;
};

// The one scoring rule: what `line` is scored as on `item`. Its entries are validated as a
// model's answer is (out-of-range pairs, self loops and duplicates dropped and counted;
// pairs ordered) when its status scores entries (status_rule), else it is an empty
// prediction. A line that needed cleaning is warned about once per process, by where it
// was read.
Prediction scored_prediction(const ResultLine& line, const Item& item);

// The same rule for a tree line: the tree (as recorded, compact JSON text) it is scored on
// when its status scores entries (status_rule) and it holds one, else null (scored as a
// missing tree). rar::scored_tree (rar/tree.hpp) reads it into a tree; a connections line
// has none.
const std::string* scored_tree_text(const ResultLine& line);

// What a run line records of one VLM config's settings ("fingerprints": config ->
// {"sha256", "settings"}): rar::config_fingerprints' settings by name and their SHA-256.
struct ConfigFingerprintRecord {
  std::string sha256;
  nlohmann::json settings = nlohmann::json::object();
};

// One {"type": "run"} line: what an invocation ran, with which settings.
struct RunRecord {
  int version = kResultsFormatVersion;
  std::string started_at;  // UTC, ISO 8601
  // The run-wide fingerprint of before per-config fingerprints ("" for an offline run).
  std::string fingerprint;
  std::map<std::string, ConfigFingerprintRecord> fingerprints;  // by config id
  std::vector<std::string> configs;
  long items = 0;
  // Every setting as it took effect (docs/FORMATS.md, "Results"), for people and merge;
  // no command reads a setting back from it.
  nlohmann::json config = nlohmann::json::object();

  // Throws rar::DataError naming `where` and the field.
  static RunRecord from_json(const nlohmann::json& line, const std::string& where);
  nlohmann::json to_json() const;
};

// One {"type": "run_end"} line: an invocation that ended (finished or stopped cleanly).
struct RunEndRecord {
  int version = kResultsFormatVersion;
  std::string started_at, finished_at;
  std::optional<double> wall_s;  // from its run line to its end
  long lines = 0;                // item lines it wrote
  bool interrupted = false;
  // The cost cap that stopped it (--max-cost, USD), when one did ("stopped_at_cost_cap").
  std::optional<double> stopped_at_cost_cap;
  // With --concurrency auto: the adaptive limiter's record ("rate": its concurrency
  // history, 429s, and the limit that bound the run; docs/VLM.md "Adaptive rate"); null when
  // concurrency was fixed.
  nlohmann::json rate;

  static RunEndRecord from_json(const nlohmann::json& line, const std::string& where);
  nlohmann::json to_json() const;
};

struct ResultsFile {
  std::vector<RunRecord> runs;  // the run lines, in file order
  // The run_end lines, in file order: one per invocation that ended; an invocation killed,
  // or written before the runner recorded its end, has none.
  std::vector<RunEndRecord> run_ends;
  // Whether it was a plain predictions file (every line offline, no run lines).
  bool plain_predictions = false;

  // The wall time of the invocations that recorded it (the sum of their wall_s: a resumed
  // run is the sum of its segments), and how many did.
  double wall_s() const;
  std::size_t timed_runs() const;
  std::vector<std::string> configs;  // config ids, in the order they first appear
  // (config, item) -> line: sample 0, the only sample of a run without --samples.
  std::map<std::pair<std::string, std::string>, ResultLine> lines;
  // (config, item, sample) -> line, for the samples 1..N-1 of a run with --samples N;
  // every reader that knows nothing of samples sees `lines` only.
  std::map<std::tuple<std::string, std::string, int>, ResultLine> sample_lines;

  // The line that counts for (config, item), or null.
  const ResultLine* find(const std::string& config, const std::string& item) const;
  // The line that counts for (config, item, sample), or null; sample 0 is find(config, item).
  const ResultLine* find(const std::string& config, const std::string& item, int sample) const;
  // How many samples `config` has: 1 + its highest sample index (1 without --samples,
  // 0 for a config with no line).
  int samples(const std::string& config) const;
  // Adds a line by the one rule: a later line of a (config, item) replaces the earlier
  // one, except that a final line is never replaced by a non-final one.
  void add(ResultLine line);
  // Every line of another file, by the same rule (for merge).
  void add(const ResultsFile& other);
};

// Reads a results file, or DIR/results.jsonl for a directory; a missing file is an empty
// ResultsFile. A line that is not JSON (torn by a crash) or of an unknown type is skipped
// with a warning; an item line with a missing or mistyped field is a rar::DataError naming
// the file, line and field.
//
// A plain predictions file (its first line has no "type") is read by read_predictions'
// rules into the same record: each line an offline `ok` line of config `label` (the
// file's stem when empty), or of the line's own "config" when it has one.
ResultsFile read_results(const std::filesystem::path& path, const std::string& label = "");

// The predictions `line`s of `config` are scored as, for each of `items` that has a line
// (scored_prediction): what `score`, the run's tables, `report` and `view` score.
std::map<std::string, Prediction> config_predictions(const ResultsFile& results,
                                                     const std::string& config,
                                                     const std::vector<const Item*>& items);
// The same for each sample of `config` (ResultsFile::samples): element s holds sample s's
// predictions; one element for a run without --samples.
std::vector<std::map<std::string, Prediction>> config_sample_predictions(
    const ResultsFile& results, const std::string& config, const std::vector<const Item*>& items);

// The name of the run at `path`: its directory's name for a directory or DIR/results.jsonl
// (also when given as ".", "x/.." or with a trailing slash), else the file's stem.
std::string run_dir_name(const std::filesystem::path& path);

// Whether `path` (a file, or a directory holding results.jsonl) is a results file of
// `rar-eval run` rather than a plain predictions file: its first line has a "type".
bool is_results_file(const std::filesystem::path& path);

}  // namespace rar
