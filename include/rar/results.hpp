// The results file of `rar-eval run` (<out>/results.jsonl, docs/FORMATS.md): one type per
// line and one reader, with one rule for which line of a (config, item) counts. Resume,
// merge, the run's tables, `report`, `score` and `sim --results` all read it through
// read_results, so they agree on every pair.
//
//   ResultsFile r = read_results("results/gpt4o");          // a dir or the file itself
//   if (const ResultLine* l = r.find("full-manual", "Bench/applaro")) use(l->edges);
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "rar/metrics.hpp"

namespace rar {

inline constexpr int kResultsFormatVersion = 1;

// The status of an item line. Final, never asked again on resume:
//   ok           an answer that parsed (or an offline prediction)
//   parse_error  a complete answer that holds no connection list
//   skipped      the item lacks what the method needs (a manual with no readable pages);
//                asking again cannot change that
// Not final, asked again on resume because asking again can change them:
//   truncated    the answer was cut at --max-tokens (finish_reason length); scored on
//                the complete entries it holds (parse strategy "partial"), never cached
//   api_error    the server refused or did not answer, after the retries
//   setup_error  a local problem (a retriever that could not be built, an unreadable
//                image), not the item's fault
bool is_final_status(const std::string& status);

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

// One {"type": "item"} line: the fields rar-eval reads back, typed; the whole line in
// `fields` (usage, served model, raw text, metrics, ...).
struct ResultLine {
  std::string config;  // run config id: "zero-shot", "rag-images/k=3/within", "chain"
  std::string method;  // the method or offline predictor
  int k = 0;           // rag-images only (0 otherwise)
  std::string retrieval;
  std::string item;  // Category/name
  std::string status, reason;
  bool offline = false;
  EdgeSet edges;  // the scored prediction: empty unless ok or truncated
  // The retriever's hits, when the line records them (lines written before the runner
  // recorded scores have none: has_retrieval_hits is false).
  std::vector<RecordedHit> retrieval_hits;
  bool has_retrieval_hits = false;
  nlohmann::json fields = nlohmann::json::object();

  bool is_final() const { return is_final_status(status); }
  // Whether `edges` is what the answer predicted (ok, truncated); any other status is
  // scored as an empty prediction.
  bool has_prediction() const { return status == "ok" || status == "truncated"; }

  // Reads an item line; throws rar::DataError naming `where` and the field.
  static ResultLine from_json(nlohmann::json line, const std::string& where);
  const nlohmann::json& to_json() const { return fields; }
};

struct ResultsFile {
  std::vector<nlohmann::json> runs;  // the {"type": "run"} lines, in file order
  // The {"type": "run_end"} lines, in file order: one per invocation that ended (finished
  // or stopped cleanly), with its "wall_s" and "finished_at"; an invocation killed, or
  // written before the runner recorded its end, has none.
  std::vector<nlohmann::json> run_ends;

  // The wall time of the invocations that recorded it (the sum of their wall_s: a resumed
  // run is the sum of its segments), and how many did.
  double wall_s() const;
  std::size_t timed_runs() const;
  std::vector<std::string> configs;  // config ids, in the order they first appear
  std::map<std::pair<std::string, std::string>, ResultLine> lines;  // (config, item) -> line

  // The line that counts for (config, item), or null.
  const ResultLine* find(const std::string& config, const std::string& item) const;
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
ResultsFile read_results(const std::filesystem::path& path);

// Whether `path` (a file, or a directory holding results.jsonl) is a results file of
// `rar-eval run` rather than a plain predictions file: its first line has a "type".
bool is_results_file(const std::filesystem::path& path);

}  // namespace rar
