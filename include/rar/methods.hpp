// The prediction methods as request builders, one registry entry each.
//
// Every method sends the same baseline (category, name, part count, the labelled parts
// overview image), the same system instruction (identify each part in the overview, find
// it in the diagrams, infer the connections) and the same output schema
// {"connections": [{"part1": i, "part2": j}]}. They differ ONLY in what they retrieve (the
// paper's: zero-shot nothing; cover-page the first page of the manual BM25 finds;
// full-manual all its pages; rag-images the manuals of the k most similar items; oracle the
// ground truth as a document), so a method is a MethodSpec: a name, the parameters it
// takes, the prompt files it renders and one retrieval hook. method_registry() is the one
// list (`rar-eval run --help` prints it); the method names, config ids, run-config
// expansion (rar/runner.hpp), the prompt files loaded, pre-flight and each config's
// fingerprint all come from it. A new method is one entry in methods.cpp plus its prompt
// files. All wording lives in prompts/*.txt with {{named}} placeholders; none is in C++.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/results.hpp"
#include "rar/vlm.hpp"

namespace rar {

enum class RetrievalScope { kWithin, kCross };
std::string to_string(RetrievalScope s);                     // "within", "cross"
RetrievalScope parse_retrieval_scope(const std::string& s);  // throws std::invalid_argument

// One run configuration of a method. k and scope only matter to a method that takes them.
struct MethodConfig {
  std::string method;
  int k = 3;
  RetrievalScope scope = RetrievalScope::kWithin;
  std::string task = kConnectionsTask;  // a task of task_registry(): what is asked
  // Stable name used in results and tables: the task's prefix ("" for connections,
  // "tree/"), the method's name, then "/k=K" when it takes k and "/SCOPE" when it takes a
  // scope: "full-manual", "rag-images/k=3/within", "tree/full-manual".
  std::string id() const;
};

// An item lacks what a method needs, and asking again will not change that (its manual has
// no readable pages, no overview could be drawn): the runner records the pair `skipped`.
class MissingMaterial : public DataError {
 public:
  using DataError::DataError;
};

// A local problem that stops a whole config rather than one item (a retriever that cannot
// be built, a missing CLIP checkpoint). The message names the flag that fixes it. The
// run's pre-flight reports it before any request; met during a run it is a setup_error,
// which is asked again on resume.
class SetupError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One item a retriever found, with what the retriever said of it, for the results line
// and `rar-eval view`: `score` is higher-is-better (BM25 score, or FAISS cosine
// similarity); `distance` is the FAISS squared L2 between unit vectors, or negative for a
// retriever that has none (BM25); `retriever` names it ("bm25", "clip", "thumbnail").
struct RetrievalHit {
  const Item* item = nullptr;
  double score = 0;
  double distance = -1;
  std::string retriever;
};

// Where retrieved material comes from: rendered pages and overviews (assets stage) and the
// two retrievers (retrieval stage). Implementations must be safe to call from several
// threads. Failures for one item throw rar::MissingMaterial naming the item and what is
// missing; anything else that fails is a setup problem.
class MaterialSource {
 public:
  virtual ~MaterialSource() = default;
  // Pre-flight: makes ready what `config` needs for every item (a retriever, its weights)
  // so that a run fails before its first request, not on every pair. Throws SetupError
  // naming the flag. The default has nothing to prepare.
  virtual void prepare(const MethodConfig& config) { (void)config; }
  // The labelled parts-overview image of an item.
  virtual std::filesystem::path overview_image(const Item& item) = 0;
  // Every page image of an item's manuals, in order (page 0 is the cover).
  virtual std::vector<std::filesystem::path> manual_pages(const Item& item) = 0;
  // Document retrieval for cover-page / full-manual: the item whose manual is found for
  // the target's "Category name" query (the target itself when retrieval works), with its
  // score; a hit whose item is null when nothing is found.
  virtual RetrievalHit find_manual(const Item& target) = 0;
  // Example retrieval for rag-images: the k most similar other items, best first.
  virtual std::vector<RetrievalHit> similar_items(const Item& target, int k,
                                                  RetrievalScope scope) = 0;
};

struct MethodSpec;

// The prompt templates of prompts/, loaded once.
class PromptSet {
 public:
  // Reads the shared templates (system, baseline, answer), every registered method's
  // prompt_files, clip_query (the CLIP text query of example retrieval) and
  // response_format.json from `dir`; throws rar::DataError naming a missing or unreadable
  // file.
  static PromptSet load(const std::filesystem::path& dir);
  // The templates dir to use when none is given: rar::default_prompts_dir() (util.hpp).
  static std::filesystem::path default_dir();

  // Fills the template's {{name}} placeholders through rar::render_template (template.hpp:
  // Mustache, values verbatim). Throws std::invalid_argument naming the template and the
  // placeholder when one has no value, or for an unknown template.
  std::string render(const std::string& template_name,
                     const std::map<std::string, std::string>& values) const;
  const nlohmann::json& response_format() const { return response_format_; }
  // The response format of `task` (its TaskSpec::response_format file); throws
  // std::invalid_argument for an unknown task.
  const nlohmann::json& response_format(const std::string& task) const;
  // A template's text as loaded (clip_query for the CLIP text query); throws
  // std::invalid_argument for an unknown template.
  const std::string& text(const std::string& template_name) const;
  // SHA-256 over the files of `template_names`, in that order, and the response format:
  // what a config's fingerprint holds of its wording, so that editing a template a config
  // never renders does not change it.
  std::string digest_of(const std::vector<std::string>& template_names) const;
  // The same over `response_format_file` instead of response_format.json (a task's).
  std::string digest_of(const std::vector<std::string>& template_names,
                        const std::string& response_format_file) const;
  // The templates a method renders: the shared system, baseline and answer, then its own.
  static std::vector<std::string> templates_of(const MethodSpec& method);
  // The digest of the templates of the five methods from before the registry, in their
  // order then: the fingerprint of results files written before fingerprints were per
  // config, so that they still resume.
  std::string legacy_digest() const;

 private:
  std::map<std::string, std::string> templates_;
  std::map<std::string, std::string> files_;  // file name -> its text as read
  nlohmann::json response_format_;
  std::map<std::string, nlohmann::json> task_formats_;  // task name -> its response format
};

// What a method's retrieval hook adds to the user message, between the baseline (with the
// overview image) and the answer instruction: text and images in order, the ids of the
// items whose material they hold and the retriever's hits for them (same order; none for
// a method that retrieves nothing).
struct Retrieved {
  std::vector<ContentPart> content;
  std::vector<std::string> items;
  std::vector<RetrievalHit> hits;
};

// A retrieval hook: fills the retrieved content of `config` for `target`, rendering the
// method's prompt files from `prompts` and fetching material from `materials`. Throws
// rar::MissingMaterial when the target lacks what the method needs.
using RetrievalHook = std::function<Retrieved(const PromptSet& prompts, MaterialSource& materials,
                                              const MethodConfig& config, const Item& target)>;

// One prompting method.
struct MethodSpec {
  std::string name;          // "rag-images": the config id's first part, the --method value
  std::string summary;       // what it retrieves, one line for `run --help`
  bool takes_k = false;      // --k multiplies its configs and is part of its config id
  bool takes_scope = false;  // so does --retrieval (within / cross category)
  // What it asks of the MaterialSource beyond pages and the overview, so that pre-flight
  // can prepare it and the run's fingerprint can include the retriever's settings.
  bool uses_document_retrieval = false;  // find_manual (BM25)
  bool uses_example_retrieval = false;   // similar_items (CLIP or thumbnail FAISS)
  // The templates it renders, without ".txt", beyond the shared system, baseline and
  // answer; PromptSet::load reads them.
  std::vector<std::string> prompt_files;
  RetrievalHook retrieve;
};

// ---- tasks: the question asked of an item -------------------------------------------
//
// A task is one TaskSpec entry of task_registry() (src/methods/tasks.cpp) and its prompt
// files: the templates that frame every method's request (its system instruction and the
// answer instruction that ends the user message, around the shared baseline and the
// method's retrieved material), its response JSON schema (prompts/, sent as
// response_format unless --no-json-schema), the methods whose retrieval it replaces (the
// tree task's oracle is the item's own manual plus its ground-truth connections) and its
// parser, which reads a reply into what a results line records. Config ids carry a task's
// prefix ("tree/full-manual"); connections has none, so every earlier run and cache keeps
// its ids.

// A reply as the task's parser read it: the strategy ("strict", "fenced", "balanced",
// "partial", "prose"; "" when nothing was read, with `error` saying why), whether the
// reading was a salvage of a cut document, and the prediction: the connection entries
// (validated, with what was dropped) or the tree as given (compact JSON) with what
// validation found in it, never repaired.
struct TaskAnswer {
  std::string strategy;
  std::string error;
  bool partial = false;
  std::vector<std::pair<long, long>> entries;  // connections
  DroppedEntries dropped;                      // connections
  std::optional<std::string> tree;             // tree: as compact JSON
  std::optional<TreeCheckRecord> tree_check;   // tree
  std::string problems;                        // tree: "missing 3; repeated 2", "" if valid
  std::size_t count = 0;                       // entries read, or leaves of the tree
  bool ok() const { return !strategy.empty(); }
};
using TaskParser = TaskAnswer (*)(std::string_view text, const Item& item);

// A method whose retrieval a task replaces, with the prompt files its hook renders.
struct TaskMethodOverride {
  std::string method;
  std::vector<std::string> prompt_files;
  RetrievalHook retrieve;
};

struct TaskSpec {
  std::string name;                              // "connections", "tree": the --task value
  std::string summary;                           // one line for `run --help`
  std::string id_prefix;                         // "" or "tree/": what config ids start with
  std::string system_template, answer_template;  // without ".txt"
  std::string response_format;                   // its JSON file in prompts/
  std::vector<TaskMethodOverride> overrides;
  TaskParser parse = nullptr;
  // The templates a config of `method` renders under this task: the system, baseline and
  // answer templates, then the method's own (or its override's).
  std::vector<std::string> templates_of(const MethodSpec& method) const;
  const TaskMethodOverride* override_of(const std::string& method) const;
};

// Every task, "connections" first (the default).
const std::vector<TaskSpec>& task_registry();
const TaskSpec* find_task(const std::string& name);  // or nullptr
const std::vector<std::string>& task_names();
// The task of a config id (its prefix), and the id without it.
const TaskSpec& task_of_config_id(const std::string& config_id);

// Every method, in report order (the order of `--method all`).
const std::vector<MethodSpec>& method_registry();
// The method named `name`, or nullptr.
const MethodSpec* find_method(const std::string& name);
// The registry's names, in its order, and whether `name` is one of them.
const std::vector<std::string>& method_names();
bool is_method(const std::string& name);

// A request ready to send, with what went into it.
struct BuiltRequest {
  ChatRequest request;
  std::vector<std::string> retrieved;  // item ids whose material was included
  std::vector<RetrievalHit> hits;      // the retriever's hits for them, in that order
  int images = 0;                      // overview + retrieved pages
};

class RequestBuilder {
 public:
  RequestBuilder(const PromptSet& prompts, MaterialSource& materials);
  // Builds the request of `config` for `target`: the shared messages around what the
  // method's retrieval hook returns. Throws rar::MissingMaterial when material the method
  // needs is missing (no manual pages, no overview), std::invalid_argument for an unknown
  // method.
  BuiltRequest build(const MethodConfig& config, const Item& target) const;

 private:
  const PromptSet& prompts_;
  MaterialSource& materials_;
};

// ---- asking the model: the one path of every request (a method's, the closed loop's) --

// What came back, and what a results line (and a sim episode's question) records of it.
struct Asked {
  ChatResult result;  // as the client returned it
  // The model asked for, the one that answered, the request hash (the cache's key), the
  // sampling settings sent, usage, list price, latency, elapsed time, cache hit, attempts,
  // finish reason; the raw text of an answer, the HTTP status of a failure. Its strings
  // have been through the client's redact().
  AnswerRecord answer;
};

// Sends `request` through `client`: its response cache, retries and backoff, rate limits,
// price table and key redaction. Never throws for API or network failures (result.ok is
// false, answer.http_status says what the server said); throws std::runtime_error for a
// local problem (an image that cannot be read or encoded), as VlmClient::complete does.
Asked ask_model(VlmClient& client, const ChatRequest& request);

// The messages of `request` as a results line records them ("prompt"): text as sent and
// each image as the absolute path of the file the client encoded, in order.
std::vector<PromptMessage> prompt_record(const ChatRequest& request);

// The sampling settings a request is sent with ("params"), from the client's options.
RequestParams params_record(const EndpointOptions& options);

}  // namespace rar
