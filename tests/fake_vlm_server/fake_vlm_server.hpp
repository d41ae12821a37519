// The project's only test double: a fake OpenAI-compatible chat-completions server on
// 127.0.0.1 with an ephemeral port, over real HTTP (cpp-httplib).
//
// It checks every request the way a strict server would (path, model, sampling parameters,
// message shape, every image a base64 data URL that decodes to a real image, optionally
// the number of images and the credentials) and answers 400 (401 for credentials) to one
// that fails, recording the problem. Answers come from a script of replies and faults
// played in order; when the script is empty, from the default answerer, which reads only the
// request: it echoes a
// {"connections": ...} document found in the user message (what the oracle method sends),
// else answers a chain over the parts the prompt names plus one pair chosen by a hash of
// the text (and the request's seed, when it has one), so that different items, and
// different seeds of one item, get different, reproducible answers.
//
// A request with "stream": true is answered with server-sent events the way OpenAI sends
// them: a comment line, chunks of choices[0].delta.content, a chunk with the
// finish_reason, a chunk with "choices": [] and the usage (when stream_options asks for
// include_usage), then "data: [DONE]". GET /v1/models lists the expected model (404 when
// models_endpoint is off; 401 when the credentials are wrong). Wrong credentials on a
// completion are a 401 too. A one-token probe (max_tokens 1, what check_endpoint sends)
// is accepted whatever max_tokens is expected.
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace httplib {
class Server;
}

namespace rar::test {

struct FakeReply {
  enum Kind {
    kAnswer,        // 200 with `text` (default answerer's text when empty)
    kStatus429,     // 429 with Retry-After: retry_after_s
    kStatus500,     // 500 with a JSON error body (`text` as a text/plain body instead, when set)
    kDrop,          // headers sent, then the connection is closed without the body
    kSlow,          // waits delay_s, then answers normally (to outlast a client timeout)
    kTruncated,     // 200 with a JSON body cut in the middle
    kHtml,          // 200 with an HTML page (a proxy's error page)
    kEmptyChoices,  // 200 with "choices": []
    kLength,        // 200, text cut short, finish_reason "length"
    kStatus400,     // 400, a request the server refuses (not retryable); `text`: as for 500
    kStreamError,   // streamed: one chunk, then data: {"error": ...} (code 500); else as 500
    // A reasoning model that spent the whole budget thinking: 200, empty content,
    // finish_reason "length", completion_tokens = the request's limit, all of them
    // completion_tokens_details.reasoning_tokens.
    kReasoningLength,
  };
  Kind kind = kAnswer;
  std::string text;
  double retry_after_s = 1;
  double delay_s = 0;
  // The response's "model": unset = the expected model; "" = no "model" field.
  std::optional<std::string> served_model;
  std::string system_fingerprint;  // sent when not empty
  long cached_tokens = -1;         // >= 0: usage.prompt_tokens_details.cached_tokens
  // >= 0: usage.completion_tokens_details.reasoning_tokens, counted in completion_tokens
  // as OpenAI counts them (the text's tokens plus these).
  long reasoning_tokens = -1;
  // Streamed answers: the pause before each chunk after the first, and a longer pause of
  // stall_s after stall_after_chunks chunks (< 0: none).
  double chunk_interval_s = 0;
  int stall_after_chunks = -1;
  double stall_s = 0;
  // A server that repeats the credential it got: "{key}" in `text` becomes the key received
  // and "{masked}" its first 6 characters, "..." and its last 4 (as OpenAI's 401 says
  // "Incorrect API key provided: sk-abc...wxyz"); a kStatus400 then sends `text` as its
  // error message.
  bool echo_key = false;
};

struct FakeExpectations {
  std::string model = "fake-vlm";
  double temperature = 0.0;
  double top_p = 1.0;
  int max_tokens = 4096;
  std::optional<int> images;           // exact image count of every request
  std::optional<std::string> api_key;  // "Authorization: Bearer <key>" required
  bool azure = false;                  // expect the Azure path and api-key header instead
  bool models_endpoint = true;         // false: GET /v1/models answers 404
  int models_status = 0;               // != 0: GET /v1/models answers this with models_body
  std::string models_body;             // (as text/html unless it starts with '{')
};

struct SeenRequest {
  std::string path;
  int images = 0;
  bool valid = true;
  std::string problem;  // why it was refused
  std::string user_text;
  nlohmann::json body;        // with data URLs replaced by their length, to keep memory small
  std::string authorization;  // the credential header as received
};

// The Batch API: POST /v1/files (multipart, purpose=batch), GET /v1/files/{id}/content,
// POST /v1/batches, GET /v1/batches/{id}, GET /v1/batches (list), POST
// /v1/batches/{id}/cancel (Azure: the same under /openai, with ?api-version). A batch moves
// validating -> in_progress -> finalizing -> completed, one state per retrieve (or per
// polls_per_state + 1 of them: slow states); its lines are answered, when it leaves
// in_progress, by the same handler as direct requests (script, faults, checks), 200s into
// the output file and the others into the error file. A batch whose input has a custom_id
// twice fails validation (duplicate_custom_id). Faults apply to the next batch created.
struct FakeBatchFaults {
  int polls_per_state = 0;
  bool expire_half = false;     // expires with its first half answered, the rest batch_expired
  bool no_output_file = false;  // completed with neither output_file_id nor error_file_id
  std::string fail_code;        // fails validation with this error code
};

// Rate limits, as a hosted API enforces them (429 storms). A request beyond a limit is
// answered 429 (with Retry-After: retry_after_s unless retry_after is false).
//   max_in_flight > 0: more than this many requests at once.
//   window_requests / window_tokens > 0: a budget per window of window_s seconds (fixed
//   windows from the first request); every answer then carries x-ratelimit-limit-,
//   x-ratelimit-remaining- and x-ratelimit-reset-requests (and -tokens), OpenAI style
//   ("1.5s"); a request's tokens are its prompt tokens plus its max_tokens.
struct FakeRateLimit {
  int max_in_flight = 0;
  bool retry_after = true;
  double retry_after_s = 1;
  int window_requests = 0;
  long window_tokens = 0;
  double window_s = 10;
};

// Holding a request (to kill the client at a known step): the next POST to `path` waits
// until release_hold(); kBefore then answers 503 without doing anything (the client never
// got past the step), kAfter does the work first (the client never heard of it).
enum class HoldMode { kBefore, kAfter };

// Serve HTTPS with this certificate and key (PEM files) instead of plain HTTP.
struct FakeTls {
  std::string cert_file, key_file;
};

class FakeVlmServer {
 public:
  // Without keep_alive every answer closes its connection, so that the server stops at
  // once when a test ends (cpp-httplib waits out idle keep-alive connections).
  // `threads`: requests handled at once (more wait for a thread).
  explicit FakeVlmServer(FakeExpectations expect = {}, bool keep_alive = false,
                         const FakeTls& tls = {}, int threads = 64);
  ~FakeVlmServer();
  FakeVlmServer(const FakeVlmServer&) = delete;
  FakeVlmServer& operator=(const FakeVlmServer&) = delete;

  // http://127.0.0.1:<port>/v1 (the base URL a client is given); https:// with TLS.
  std::string base_url() const;
  std::string root_url() const;  // http://127.0.0.1:<port>
  int port() const { return port_; }

  void script(std::vector<FakeReply> replies);  // appended to the queue
  // After the script runs out, each request is answered with a fault with probability
  // `rate`, its kind drawn uniformly from `kinds` (seeded: the same sequence of draws every
  // run). A kSlow fault waits `slow_s`.
  void set_random_faults(double rate, std::vector<FakeReply::Kind> kinds, unsigned seed,
                         double slow_s);
  std::map<std::string, int> fault_counts() const;  // by kind name, injected so far
  static std::string kind_name(FakeReply::Kind kind);
  void set_delay(double seconds);  // added before every answer
  void set_rate_limit(FakeRateLimit limit);
  int status_429_count() const;  // 429s answered by the rate limit
  void set_expectations(FakeExpectations expect);

  std::vector<SeenRequest> requests() const;
  int request_count() const;
  int invalid_count() const;
  int max_in_flight() const;         // most requests handled at the same time
  int models_request_count() const;  // GET /v1/models requests (not in requests())

  // The Batch API (see FakeBatchFaults).
  void set_batch_faults(FakeBatchFaults faults);
  void hold_next_post(const std::string& path, HoldMode mode);
  int held_count() const;  // requests that reached a hold
  void release_hold();
  // How often each custom_id was submitted in a created batch (never twice, says the
  // journal's promise).
  std::map<std::string, int> batch_submissions() const;
  int batches_created() const;
  int batch_polls() const;  // GET /v1/batches/{id}
  int uploads() const;
  std::vector<nlohmann::json> batch_create_bodies() const;  // as received
  // Each upload's form fields: {"purpose": ..., "file": <file name>} (+ any other field).
  std::vector<nlohmann::json> upload_fields() const;
  std::vector<nlohmann::json> batches() const;  // every batch object, in creation order
  std::vector<std::string> batch_lines(const std::string& batch_id) const;  // its custom_ids

  // The default answerer's text for a request body; a request with a "seed" gets the
  // extra pair chosen by a hash of the text and the seed (run --samples: one answer per
  // seed), one without by the text alone.
  static std::string default_answer(const std::string& user_text,
                                    std::optional<long> seed = std::nullopt);

 private:
  void handle(const std::string& path, const std::string& auth, const std::string& body,
              void* response);
  bool wait(double seconds);  // false when the server stops meanwhile

  std::unique_ptr<httplib::Server> server_;
  std::thread thread_;
  int port_ = 0;
  bool tls_ = false;
  mutable std::mutex mu_;
  std::condition_variable stop_cv_;
  bool stopping_ = false;
  FakeExpectations expect_;
  std::deque<FakeReply> script_;
  double delay_s_ = 0;
  std::vector<SeenRequest> seen_;
  double fault_rate_ = 0, slow_s_ = 0;
  std::vector<FakeReply::Kind> fault_kinds_;
  std::mt19937 fault_rng_;
  std::map<std::string, int> fault_counts_;
  int in_flight_ = 0, max_in_flight_ = 0;
  int models_requests_ = 0;
  FakeRateLimit rate_;
  int rate_429_ = 0;
  double window_start_ = -1;  // seconds on the steady clock
  int window_used_requests_ = 0;
  long window_used_tokens_ = 0;

  struct Batch {
    nlohmann::json object;
    std::vector<nlohmann::json> lines;
    std::string auth;
    FakeBatchFaults faults;
    int polls_in_state = 0;
  };
  void register_batch_api();
  bool hold(const std::string& path, HoldMode mode);  // true: this request is held
  // One retrieve's worth of progress of batch `index` (takes mu_ itself; answers the
  // lines through handle() without it).
  void advance(std::size_t index);
  std::string add_file(const std::string& filename, const std::string& purpose,
                       std::string content);                          // mu_ held
  std::map<std::string, std::pair<std::string, std::string>> files_;  // id -> name, content
  std::vector<Batch> batches_;
  FakeBatchFaults batch_faults_;
  std::map<std::string, int> submissions_;
  std::vector<nlohmann::json> create_bodies_, upload_fields_;
  int batch_polls_ = 0, uploads_ = 0;
  std::string hold_path_;
  HoldMode hold_mode_ = HoldMode::kBefore;
  int held_ = 0;
  bool hold_released_ = false;
  std::condition_variable hold_cv_;
};

}  // namespace rar::test
