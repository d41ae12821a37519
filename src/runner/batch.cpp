// Batch API runs: the two passes, the input files, the journal, upload, submission,
// polling, and the join of output and error files on custom_id (docs/VLM.md "Batch runs").
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <fstream>
#include <iostream>
#include <set>
#include <stdexcept>
#include <thread>

#include "rar/log.hpp"
#include "rar/run_settings.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

bool terminal(const std::string& status) {
  return status == "completed" || status == "failed" || status == "expired" ||
         status == "cancelled";
}

// One input file and the batch made of it, as the journal knows them.
struct Chunk {
  std::string id;                   // unique in the journal, and the batch's metadata
  std::vector<std::string> hashes;  // the custom_ids it holds
  std::string input;                // file name of its input, in the results dir
  std::string file_id, batch_id, status;
  std::string output_file_id, error_file_id;
  std::string errors;      // a failed batch's errors, "code: message; ..."
  bool abandoned = false;  // planned but never uploaded by a run that was stopped
  bool live() const { return !abandoned && !(!batch_id.empty() && terminal(status)); }
};

// The journal: one JSON event per line, appended and fsynced (DurableLog) before the
// request of the step it announces is sent, replayed at start. A torn last line (a kill
// mid-append) is ignored.
class Journal {
 public:
  explicit Journal(const fs::path& path) : path_(path) {
    if (fs::exists(path)) replay(read_file(path));
    log_ = std::make_unique<DurableLog>(path);
  }
  std::vector<Chunk>& chunks() { return chunks_; }
  Chunk* find(const std::string& id) {
    for (Chunk& c : chunks_)
      if (c.id == id) return &c;
    return nullptr;
  }
  void append(const json& event) {
    log_->append(event.dump());
    apply(event);
  }
  const fs::path& path() const { return path_; }

 private:
  void replay(const std::string& text) {
    std::size_t pos = 0;
    while (pos < text.size()) {
      std::size_t eol = text.find('\n', pos);
      if (eol == std::string::npos) break;  // torn last line
      json e = json::parse(text.substr(pos, eol - pos), nullptr, false);
      pos = eol + 1;
      if (e.is_object()) apply(e);
    }
  }
  void apply(const json& e) {
    const std::string ev = e.value("event", ""), id = e.value("chunk", "");
    if (ev == "chunk") {
      Chunk c;
      c.id = id;
      c.input = e.value("input", "");
      for (const json& h : e.value("hashes", json::array())) c.hashes.push_back(h);
      chunks_.push_back(std::move(c));
      return;
    }
    Chunk* c = find(id);
    if (!c) return;
    if (ev == "uploaded") c->file_id = e.value("file_id", "");
    if (ev == "abandoned") c->abandoned = true;
    if (ev == "created" || ev == "status") {
      if (e.contains("batch_id")) c->batch_id = e.value("batch_id", "");
      c->status = e.value("status", c->status);
      c->output_file_id = e.value("output_file_id", c->output_file_id);
      c->error_file_id = e.value("error_file_id", c->error_file_id);
      c->errors = e.value("errors", c->errors);
    }
  }

  fs::path path_;
  std::vector<Chunk> chunks_;
  std::unique_ptr<DurableLog> log_;
};

std::string utc_stamp() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", std::gmtime(&t));
  return buf;
}

// A Batch API input line: the request hash as custom_id, the chat body as the client made it.
std::string batch_line(const std::string& hash, const std::string& endpoint,
                       const std::string& body) {
  return "{\"custom_id\":" + json(hash).dump() +
         ",\"method\":\"POST\",\"url\":" + json(endpoint).dump() + ",\"body\":" + body + "}\n";
}

// The deferred requests cut into input files of at most max_lines lines and max_bytes bytes.
std::vector<std::vector<std::string>> split_lines(const std::map<std::string, std::string>& lines,
                                                  const BatchOptions& o) {
  std::vector<std::vector<std::string>> out;
  std::size_t bytes = 0;
  for (const auto& [hash, line] : lines) {
    if (line.size() > o.max_bytes)
      throw std::runtime_error(fmt::format(
          "the request {} is {} bytes, more than a batch input file may hold ({} bytes, "
          "--batch-max-bytes); lower --dpi or --image-max-side, or run it without --batch",
          hash.substr(0, 12), line.size(), o.max_bytes));
    if (out.empty() || out.back().size() >= o.max_lines || bytes + line.size() > o.max_bytes) {
      out.emplace_back();
      bytes = 0;
    }
    out.back().push_back(hash);
    bytes += line.size();
  }
  return out;
}

// The run is being stopped (SIGINT): batches stay as they are.
struct Stopped {};

json parse_api_json(const ApiResponse& r, const std::string& what) {
  if (!r.ok && r.error == "cancelled") throw Stopped{};
  if (!r.ok) throw std::runtime_error(what + ": " + r.error);
  json j = json::parse(r.body, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    throw std::runtime_error(what + ": the answer is not a JSON object");
  return j;
}

std::string str_field(const json& j, const char* key) {
  return j.contains(key) && j[key].is_string() ? j[key].get<std::string>() : std::string();
}

// A batch's errors ({"data": [{"code", "message"}]}) as "code: message; ...".
std::string batch_errors(const json& batch) {
  std::string out;
  if (batch.contains("errors") && batch["errors"].is_object() && batch["errors"].contains("data") &&
      batch["errors"]["data"].is_array())
    for (const json& e : batch["errors"]["data"])
      if (e.is_object())
        out += (out.empty() ? "" : "; ") + str_field(e, "code") + ": " + str_field(e, "message");
  return out;
}

// The multipart/form-data body of a file upload (CreateFileRequest: purpose, file).
std::string multipart(const std::string& boundary, const std::string& filename,
                      const std::string& content) {
  return "--" + boundary +
         "\r\nContent-Disposition: form-data; name=\"purpose\"\r\n\r\nbatch\r\n--" + boundary +
         "\r\nContent-Disposition: form-data; name=\"file\"; filename=\"" + filename +
         "\"\r\nContent-Type: application/jsonl\r\n\r\n" + content + "\r\n--" + boundary + "--\r\n";
}

// Sleeps `seconds` unless `stop` turns true first; false when stopped.
bool sleep_unless(double seconds, const std::atomic<bool>& stop) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < until) {
    if (stop) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return !stop;
}

void add_totals(RunTotals& into, const RunTotals& t) {
  into.done += t.done;
  into.ok += t.ok;
  into.parse_errors += t.parse_errors;
  into.truncated += t.truncated;
  into.api_errors += t.api_errors;
  into.setup_errors += t.setup_errors;
  into.skipped += t.skipped;
  into.billed_answers += t.billed_answers;
  into.billed_batch_answers += t.billed_batch_answers;
  into.billed_prompt_tokens += t.billed_prompt_tokens;
  into.billed_cached_prompt_tokens += t.billed_cached_prompt_tokens;
  into.billed_completion_tokens += t.billed_completion_tokens;
  into.billed_reasoning_tokens += t.billed_reasoning_tokens;
  into.billed_cost_usd += t.billed_cost_usd;
  into.cache_hits += t.cache_hits;
  into.cache_hits_cost_usd += t.cache_hits_cost_usd;
  into.latencies_s.insert(into.latencies_s.end(), t.latencies_s.begin(), t.latencies_s.end());
  into.wall_s += t.wall_s;
  into.interrupted |= t.interrupted;
  if (into.breaker.empty()) into.breaker = t.breaker;
}

class BatchDriver {
 public:
  BatchDriver(VlmClient& client, const fs::path& out_dir, const BatchOptions& o,
              const std::atomic<bool>& stop, bool quiet)
      : client_(client),
        out_(out_dir),
        o_(o),
        stop_(stop),
        quiet_(quiet),
        journal_(out_dir / "batch-journal.jsonl") {}

  // Cancels every live batch of the journal; returns how many.
  int cancel_all() {
    int n = 0;
    for (Chunk& c : journal_.chunks()) {
      if (!c.live()) continue;
      if (c.batch_id.empty() && !c.file_id.empty()) find_created(c);
      if (c.batch_id.empty()) continue;
      json b = parse_api_json(
          client_.api_request("/batches/" + c.batch_id + "/cancel", "", "application/json"),
          "cancelling batch " + c.batch_id);
      record_status(c, b);
      std::cout << "cancelled batch " << c.batch_id << " (" << c.hashes.size()
                << " requests): " << c.status << "\n";
      ++n;
    }
    return n;
  }

  // Asks every deferred request through batches until each is answered, failed or the
  // submissions run out; returns the answers, or nullopt when stopped.
  std::optional<std::map<std::string, BatchAnswer>> answer(
      const std::map<std::string, std::string>& deferred) {
    try {
      return answer_or_throw(deferred);
    } catch (const Stopped&) {
      return std::nullopt;
    }
  }

  std::optional<std::map<std::string, BatchAnswer>> answer_or_throw(
      const std::map<std::string, std::string>& deferred) {
    std::map<std::string, BatchAnswer> answers;
    std::map<std::string, BatchAnswer> failed;  // no batch answered these, and why
    std::set<std::string> fetched;              // chunks whose files were read now
    // A chunk journaled but never uploaded (a kill before its file id came back): no
    // batch holds its requests, so they go to a new chunk.
    for (Chunk& c : journal_.chunks())
      if (!c.abandoned && c.file_id.empty()) {
        journal_.append({{"event", "abandoned"}, {"chunk", c.id}});
        c.abandoned = true;
      }
    // The chunks live at some point of this invocation: a batch of those that fails is
    // not asked again now (it would fail the same way); one found failed in the journal
    // (a failure an earlier run recorded) is asked again.
    for (const Chunk& c : journal_.chunks())
      if (c.live()) seen_live_.insert(c.id);
    auto settled = [&](const std::string& h) { return answers.count(h) || failed.count(h); };
    auto all_settled = [&] {
      for (const auto& [hash, body] : deferred)
        if (!settled(hash)) return false;
      return true;
    };
    for (int submissions = 0;;) {
      // An uploaded chunk without its batch id: the batch a killed run created, or a new one.
      for (Chunk& c : journal_.chunks())
        if (!c.abandoned && c.batch_id.empty() && !c.file_id.empty() && !find_created(c)) create(c);
      // The files of every finished batch holding a request still wanted.
      for (Chunk& c : journal_.chunks()) {
        if (c.live() || c.abandoned || fetched.count(c.id)) continue;
        bool wanted = false;
        for (const std::string& h : c.hashes) wanted |= deferred.count(h) && !settled(h);
        if (!wanted) continue;
        fetched.insert(c.id);
        read_files(c, deferred, answers);
        if (c.status == "failed" && seen_live_.count(c.id))
          for (const std::string& h : c.hashes)
            if (deferred.count(h) && !settled(h))
              failed.emplace(h, BatchAnswer{c.batch_id, 0, "",
                                            "failed" + (c.errors.empty() ? "" : ": " + c.errors)});
      }
      if (all_settled()) break;
      // What no live batch holds is submitted (again: what expired or went unanswered).
      std::set<std::string> held;
      for (const Chunk& c : journal_.chunks())
        if (c.live()) held.insert(c.hashes.begin(), c.hashes.end());
      std::map<std::string, std::string> todo;
      for (const auto& [hash, body] : deferred)
        if (!settled(hash) && !held.count(hash))
          todo.emplace(hash, batch_line(hash, client_.batch_endpoint(), body));
      if (!todo.empty() && submissions >= o_.max_rounds) {
        for (const auto& [hash, line] : todo)
          failed.emplace(hash, BatchAnswer{"", 0, "",
                                           fmt::format("no batch answered it in {} submissions",
                                                       submissions)});
        todo.clear();
      }
      if (!todo.empty()) {
        submit(todo, submissions);
        ++submissions;
      }
      if (stop_) return std::nullopt;
      bool any_live = false;
      for (const Chunk& c : journal_.chunks()) any_live |= c.live();
      if (!any_live && todo.empty()) {
        if (all_settled()) break;
        continue;  // the next pass marks what is left
      }
      if (any_live && !poll()) return std::nullopt;
    }
    answers.merge(failed);
    return answers;
  }

  std::vector<std::string> live_batches() {
    std::vector<std::string> out;
    for (const Chunk& c : journal_.chunks())
      if (c.live() && !c.batch_id.empty()) out.push_back(c.batch_id);
    return out;
  }

 private:
  void submit(const std::map<std::string, std::string>& todo, int round) {
    const std::string stamp = utc_stamp();
    int n = 0;
    for (const std::vector<std::string>& hashes : split_lines(todo, o_)) {
      Chunk c;
      c.id = fmt::format("{}-r{}-{}", stamp, round, ++n);
      while (journal_.find(c.id)) c.id += "x";
      c.input = "batch-input-" + c.id + ".jsonl";
      c.hashes = hashes;
      std::string content;
      for (const std::string& h : hashes) content += todo.at(h);
      write_file_atomic(out_ / c.input, content);
      journal_.append({{"event", "chunk"},
                       {"chunk", c.id},
                       {"input", c.input},
                       {"round", round},
                       {"bytes", content.size()},
                       {"hashes", c.hashes}});
      Chunk& j = *journal_.find(c.id);
      seen_live_.insert(c.id);
      if (stop_) {  // nothing sent for it: its requests go to a later chunk
        journal_.append({{"event", "abandoned"}, {"chunk", c.id}});
        continue;
      }
      upload(j, content);
      create(j);
      if (!quiet_)
        rar::log::info("batch {}: {} requests ({} bytes) submitted", j.batch_id, hashes.size(),
                       content.size());
    }
  }

  void upload(Chunk& c, const std::string& content) {
    const std::string boundary = "rar-eval-" + sha256_hex(content).substr(0, 32);
    json f = parse_api_json(client_.api_request("/files", multipart(boundary, c.input, content),
                                                "multipart/form-data; boundary=" + boundary),
                            "uploading " + (out_ / c.input).string());
    const std::string id = str_field(f, "id");
    if (id.empty()) throw std::runtime_error("uploading " + c.input + ": the answer has no id");
    journal_.append({{"event", "uploaded"}, {"chunk", c.id}, {"file_id", id}});
  }

  // A batch created for the chunk by a run killed before it could record it: found by
  // the chunk id in the metadata.
  bool find_created(Chunk& c) {
    std::string after;
    for (int page = 0; page < 20; ++page) {
      std::string path = "/batches?limit=100" + (after.empty() ? "" : "&after=" + after);
      json list = parse_api_json(client_.api_request(path), "listing batches");
      if (!list.contains("data") || !list["data"].is_array()) return false;
      for (const json& b : list["data"]) {
        if (!b.is_object() || !b.contains("metadata") || !b["metadata"].is_object()) continue;
        if (str_field(b["metadata"], "rar_eval_chunk") == c.id &&
            str_field(b, "input_file_id") == c.file_id) {
          if (!quiet_)
            rar::log::info("re-attached to batch {} (chunk {})", str_field(b, "id"), c.id);
          record_status(c, b);
          return true;
        }
        after = str_field(b, "id");
      }
      if (!list.value("has_more", false)) break;
    }
    return false;
  }

  bool create(Chunk& c) {
    json body{
        {"input_file_id", c.file_id},
        {"endpoint", client_.batch_endpoint()},
        {"completion_window", "24h"},
        {"metadata",
         {{"rar_eval_run", out_.filename().string().substr(0, 500)}, {"rar_eval_chunk", c.id}}}};
    json b = parse_api_json(client_.api_request("/batches", body.dump(), "application/json"),
                            "creating a batch of " + c.input);
    if (str_field(b, "id").empty())
      throw std::runtime_error("creating a batch of " + c.input + ": the answer has no id");
    record_status(c, b);
    return true;
  }

  void record_status(Chunk& c, const json& b) {
    json e{{"event", c.batch_id.empty() ? "created" : "status"},
           {"chunk", c.id},
           {"batch_id", str_field(b, "id")},
           {"status", str_field(b, "status")}};
    if (!str_field(b, "output_file_id").empty())
      e["output_file_id"] = str_field(b, "output_file_id");
    if (!str_field(b, "error_file_id").empty()) e["error_file_id"] = str_field(b, "error_file_id");
    if (std::string errors = batch_errors(b); !errors.empty()) e["errors"] = errors;
    journal_.append(e);
  }

  // Polls every live batch, with backoff, until all are terminal; false when stopped.
  bool poll() {
    double delay = o_.poll_initial_s;
    while (true) {
      if (!sleep_unless(delay, stop_)) return false;
      bool any_live = false;
      for (Chunk& c : journal_.chunks()) {
        if (c.abandoned || c.batch_id.empty() || terminal(c.status)) continue;
        json b = parse_api_json(client_.api_request("/batches/" + c.batch_id),
                                "polling batch " + c.batch_id);
        const std::string before = c.status;
        if (str_field(b, "status") != before || terminal(str_field(b, "status"))) {
          record_status(c, b);
          if (!quiet_) rar::log::info("batch {}: {}", c.batch_id, c.status);
        }
        any_live |= !terminal(c.status);
        if (stop_) return false;
      }
      if (!any_live) return true;
      delay = std::min(o_.poll_max_s, delay * 1.5);
    }
  }

  void read_files(const Chunk& c, const std::map<std::string, std::string>& deferred,
                  std::map<std::string, BatchAnswer>& answers) {
    if (c.status == "completed" && c.output_file_id.empty() && c.error_file_id.empty())
      rar::log::warn(
          "batch {} is completed with no output_file_id nor error_file_id: its {} "
          "requests are submitted again",
          c.batch_id, c.hashes.size());
    const std::set<std::string> holds(c.hashes.begin(), c.hashes.end());
    int read = 0, unknown = 0;
    for (const std::string& file : {c.output_file_id, c.error_file_id}) {
      if (file.empty()) continue;
      ApiResponse r = client_.api_request("/files/" + file + "/content");
      if (!r.ok && r.error == "cancelled") throw Stopped{};
      if (!r.ok)
        throw std::runtime_error("downloading " + file + " of batch " + c.batch_id + ": " +
                                 r.error);
      for (auto& [id, a] :
           read_batch_answers(r.body, "file " + file + " of batch " + c.batch_id, c.batch_id)) {
        if (!holds.count(id) || !deferred.count(id)) {
          ++unknown;
          continue;
        }
        ++read;
        answers.insert_or_assign(id, std::move(a));
      }
    }
    if (unknown > 0)
      rar::log::warn("batch {}: {} answers with a custom_id this run does not ask for; ignored",
                     c.batch_id, unknown);
    if (!quiet_)
      rar::log::info("batch {} ({}): {} of its {} requests answered", c.batch_id, c.status, read,
                     c.hashes.size());
  }

  VlmClient& client_;
  fs::path out_;
  BatchOptions o_;
  const std::atomic<bool>& stop_;
  bool quiet_;
  Journal journal_;
  std::set<std::string> seen_live_;
};

}  // namespace

BatchOptions run_batch_options(const RunSettings& s) {
  BatchOptions o;
  o.max_lines = static_cast<std::size_t>(s.batch_max_lines);
  o.max_bytes = static_cast<std::uint64_t>(s.batch_max_bytes);
  o.poll_initial_s = s.batch_poll_s;
  o.poll_max_s = std::max(s.batch_poll_s, s.batch_poll_max_s);
  o.cancel = s.batch_cancel;
  o.export_file = s.batch_export;
  o.import_file = s.batch_import;
  return o;
}

std::map<std::string, BatchAnswer> read_batch_answers(const std::string& text,
                                                      const std::string& source,
                                                      const std::string& batch_id) {
  std::map<std::string, BatchAnswer> out;
  std::size_t pos = 0;
  int n = 0;
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    std::string line = text.substr(pos, eol == std::string::npos ? std::string::npos : eol - pos);
    pos = eol == std::string::npos ? text.size() : eol + 1;
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = fmt::format("{}: line {}", source, n);
    json j = json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object()) throw DataError(where + ": not a JSON object");
    if (!j.contains("custom_id") || !j["custom_id"].is_string())
      throw DataError(where + ": custom_id: missing or not a string");
    BatchAnswer a;
    a.batch_id = batch_id;
    const json response = j.value("response", json());
    const json error = j.value("error", json());
    if (response.is_object() && response.contains("status_code")) {
      if (!response["status_code"].is_number_integer())
        throw DataError(where + ": response.status_code: not an integer");
      a.status_code = response["status_code"].get<int>();
      const json body = response.value("body", json());
      a.body = body.is_string() ? body.get<std::string>() : body.dump();
    } else if (error.is_object()) {
      const std::string code = str_field(error, "code");
      if (code == "batch_expired" || code == "batch_cancelled") continue;  // to ask again
      a.error = code + ": " + str_field(error, "message");
    } else {
      throw DataError(where + ": neither a response with a status_code nor an error");
    }
    if (!out.emplace(j["custom_id"].get<std::string>(), std::move(a)).second)
      throw DataError(where + ": custom_id " + j["custom_id"].get<std::string>() +
                      " answered twice");
  }
  return out;
}

RunTotals run_batch(const Dataset& dataset, const RunnerOptions& options, VlmClient& client,
                    MaterialSource* materials, const PromptSet* prompts,
                    const std::vector<RunConfig>& configs, const std::vector<const Item*>& items,
                    const std::atomic<bool>& stop, const BatchOptions& batch) {
  const auto started = std::chrono::steady_clock::now();
  fs::create_directories(options.out_dir);
  if (batch.cancel) {
    BatchDriver driver(client, options.out_dir, batch, stop, options.quiet);
    int n = driver.cancel_all();
    std::cout << (n == 0 ? "no live batch in " : fmt::format("cancelled {} batches of ", n))
              << (options.out_dir / "batch-journal.jsonl").string() << "\n";
    RunTotals t;
    return t;
  }
  // Pass 1: cache hits are written, every other request is deferred.
  client.set_batch_answers(std::make_shared<const std::map<std::string, BatchAnswer>>());
  RunTotals first = Runner(dataset, options, &client, materials, prompts).run(configs, items, stop);
  std::map<std::string, std::string> deferred = client.take_deferred();
  if (stop || deferred.empty()) {
    client.set_batch_answers(nullptr);
    return first;
  }

  std::shared_ptr<std::map<std::string, BatchAnswer>> answers;
  if (!batch.export_file.empty()) {
    std::string content;
    for (const auto& [hash, body] : deferred)
      content += batch_line(hash, client.batch_endpoint(), body);
    write_file_atomic(batch.export_file, content);
    std::cout << "wrote " << deferred.size() << " requests to " << batch.export_file.string()
              << " (Batch API JSONL; nothing was sent). Answer it (vLLM: python -m "
                 "vllm.entrypoints.openai.run_batch -i FILE -o OUT --model MODEL), then run "
                 "the same command with --batch-import OUT instead of --batch-export\n";
    client.set_batch_answers(nullptr);
    return first;
  }
  if (!batch.import_file.empty()) {
    answers = std::make_shared<std::map<std::string, BatchAnswer>>(
        read_batch_answers(read_file(batch.import_file), batch.import_file.string(),
                           "import:" + batch.import_file.filename().string()));
    std::size_t missing = 0;
    for (const auto& [hash, body] : deferred) missing += answers->count(hash) ? 0 : 1;
    if (missing > 0)
      rar::log::warn(
          "{}: {} of the {} requests asked have no answer in it (another run's file?); they "
          "stay unanswered",
          batch.import_file.string(), missing, deferred.size());
  } else {
    BatchDriver driver(client, options.out_dir, batch, stop, options.quiet);
    auto got = driver.answer(deferred);
    if (!got) {
      std::vector<std::string> live = driver.live_batches();
      std::string ids;
      for (const std::string& id : live) ids += (ids.empty() ? "" : ", ") + id;
      std::cout << "stopped: " << live.size() << " batches keep running at the server"
                << (ids.empty() ? "" : " (" + ids + ")")
                << "; run the same command to resume (it re-attaches to them and submits "
                   "nothing twice), or add --batch-cancel to cancel them\n";
      first.interrupted = true;
      client.set_batch_answers(nullptr);
      return first;
    }
    answers = std::make_shared<std::map<std::string, BatchAnswer>>(std::move(*got));
  }

  // Pass 2: the same solvers, answered from the batches; their failures are the lines'
  // statuses already, so the circuit breaker stays off.
  client.set_batch_answers(answers);
  RunnerOptions second_options = options;
  second_options.max_consecutive_api_errors = 0;
  RunTotals second =
      Runner(dataset, second_options, &client, materials, prompts).run(configs, items, stop);
  client.set_batch_answers(nullptr);
  (void)client.take_deferred();  // none unless an answer was missing: not written
  RunTotals total = second;
  total.resumed = std::max(0, second.resumed - first.done);
  RunTotals counts = first;
  counts.interrupted = false;
  counts.wall_s = 0;
  add_totals(total, counts);
  // The whole invocation: the batches' wait included.
  total.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return total;
}

}  // namespace rar
