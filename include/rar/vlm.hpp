// A client for OpenAI-compatible chat-completions endpoints (OpenAI, Azure OpenAI, vLLM,
// llama.cpp's llama-server, Ollama) built for long paid benchmark runs:
//   - text + image messages; images are re-encoded (JPEG/PNG, max side, quality) and sent
//     as base64 data URLs;
//   - retries with exponential backoff and jitter on 429, 5xx, network errors and garbled
//     bodies, honouring Retry-After; a bounded number of requests in flight and optional
//     requests-per-minute / tokens-per-minute limits;
//   - a SQLite response cache keyed by the SHA-256 of the canonical request (model,
//     parameters, messages, the bytes of every image); only successes are stored, and not
//     answers cut by max_tokens (finish_reason "length"); a hit is marked and never
//     reported as model latency;
//   - finish_reason, token usage (cached prompt tokens too), the model that answered and
//     cost (from a price table) recorded per call;
//   - optional streaming (server-sent events), where the timeout is an idle timeout;
//   - a pre-flight check of the endpoint (check_endpoint) that fails fast.
// The API key is read from the environment variable the options name and is never written
// anywhere: not to logs, results, the cache or error messages.
//
// One VlmClient is shared by all workers of a run; complete() is thread-safe.
#pragma once

#include <atomic>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace rar {

// How images are re-encoded before they are sent.
struct ImageOptions {
  std::string format = "jpeg";  // "jpeg" or "png"
  int max_side = 1536;          // longer side in pixels after downscaling (never upscaled)
  int quality = 85;             // JPEG quality 1-100 (ignored for PNG)
  std::string detail = "auto";  // OpenAI image detail: "low", "high" or "auto"
};

// USD per million tokens, for one model.
struct Price {
  double input_per_mtok = 0;
  double output_per_mtok = 0;
  // Prompt tokens the server answered from its prompt cache
  // (usage.prompt_tokens_details.cached_tokens); < 0: no cached rate, they cost
  // input_per_mtok like the others.
  double cached_input_per_mtok = -1;
  // Batch API prices (about half the list price); < 0: none, and a batch answer is priced
  // at list (warned about once).
  double batch_input_per_mtok = -1;
  double batch_output_per_mtok = -1;
};

struct EndpointOptions {
  std::string base_url;  // e.g. https://api.openai.com/v1, http://127.0.0.1:8080/v1
  std::string model;
  std::string api_key_env = "OPENAI_API_KEY";  // the variable's NAME; empty = no key
  // Azure OpenAI: POST {base_url}/openai/deployments/{deployment}/chat/completions
  // ?api-version=..., key in an "api-key" header.
  bool azure = false;
  std::string azure_deployment;  // defaults to `model`
  std::string azure_api_version = "2024-06-01";

  double temperature = 0.0;
  int max_tokens = 4096;
  // The body field that carries max_tokens: "max_tokens", or "max_completion_tokens", which
  // OpenAI's newer models (o-series, gpt-5) require instead. Not part of the cache key: the
  // same limit under either name is the same request.
  std::string max_tokens_field = "max_tokens";
  double top_p = 1.0;
  std::optional<long> seed;
  bool json_schema = true;  // send the request's response_format when it has one
  // Reasoning models (o-series, gpt-5): "low", "medium" or "high", sent as
  // "reasoning_effort"; empty: not sent (and not part of the cache key, so caches written
  // without it stay valid).
  std::string reasoning_effort;

  // Without stream, timeout_s bounds the whole request (a generation that takes longer
  // times out on every retry). With stream it is an idle timeout: the request is aborted
  // when no byte arrives for timeout_s, however long the answer keeps coming.
  double timeout_s = 300;
  double connect_timeout_s = 15;  // TCP + TLS connect
  // Ask for the answer as server-sent events ("stream": true, with
  // "stream_options": {"include_usage": true}). The answer, and the cache key, are the
  // same as without.
  bool stream = false;
  // TLS. The server's certificate and host name are always checked, against the system's
  // CA store unless ca_bundle names a PEM file of CAs to trust instead (a private server
  // behind a company CA). insecure turns both checks off, for a self-signed test server
  // only; the client warns about it when it is made, and the run records it.
  std::string ca_bundle;
  bool insecure = false;
  int max_retries = 6;  // retries after the first attempt
  double backoff_initial_s = 1.0;
  double backoff_max_s = 60.0;
  double retry_after_max_s = 600;  // a longer Retry-After is clamped to this

  int concurrency = 8;  // requests in flight at once (adaptive: where it starts)
  // --concurrency auto:START:MIN:MAX (docs/VLM.md "Adaptive rate"): the limit of requests in
  // flight moves between concurrency_min and concurrency_max: a 429 or a Retry-After halves
  // it (at most once per cooldown, one model latency), each answer raises it by 1/limit
  // (one per round of answers); and the server's x-ratelimit-remaining-requests/-tokens and
  // x-ratelimit-reset-requests/-tokens headers pace the requests so that its remaining
  // budget is not exceeded before it resets.
  bool adaptive = false;
  int concurrency_min = 1, concurrency_max = 64;
  double rpm = 0;  // requests per minute; 0 = unlimited
  double tpm = 0;  // tokens per minute (estimated before, corrected after); 0 = unlimited

  std::map<std::string, Price> prices;  // by model name
  ImageOptions images;

  // The cost cap (--max-cost): > 0 stops sending once the answers billed (at list, or batch,
  // price) reach it. A request is sent only while billed + the estimated cost of the
  // requests in flight is below the cap, so the sum ends within one request's cost of it;
  // the refused ones come back with cost_capped. 0: no cap. Needs the model's price.
  double max_cost_usd = 0;
};

// What the client's rate limiting did (VlmClient::rate_report): the limit of requests in
// flight over time, the 429s, and how long requests waited for each limit; `bound` names
// the limit that held them longest ("concurrency", "429 backoff", "rpm", "tpm",
// "x-ratelimit-requests", "x-ratelimit-tokens"), or "none" when no request waited.
struct RateChange {
  double t_s = 0;  // seconds since the client was made
  int concurrency = 0;
  std::string why;  // "start", "429", "retry-after", "answers"
};
struct RateReport {
  bool adaptive = false;
  int start = 0, min = 0, max = 0, final = 0, lowest = 0, highest = 0;
  long answers = 0, status_429 = 0, retry_afters = 0, cuts = 0;
  std::vector<RateChange> history;  // the first 1000 changes
  bool history_truncated = false;
  std::map<std::string, double> wait_s;  // by limit
  std::string bound = "none";
  nlohmann::json to_json() const;
  std::string text() const;  // one line for the run's summary
};

// What a request is expected to cost before it is sent (VlmClient::estimate).
struct RequestEstimate {
  long requests = 0;
  long images = 0;
  // Text: a stated approximation, 4 characters of UTF-8 per token (OpenAI's rule of thumb
  // for English), plus 3 tokens per message and 3 to prime the answer (its cookbook's count
  // for chat messages) and the response_format schema as text. Images: OpenAI's per-tile
  // rule for the detail level and the size of each image as it is sent (image_tokens).
  long text_tokens = 0;
  long image_tokens = 0;
  long completion_tokens = 0;  // as the caller expects (estimate() leaves it 0)
  long prompt_tokens() const { return text_tokens + image_tokens; }
  RequestEstimate& operator+=(const RequestEstimate& o);
};

// OpenAI's documented image tokens (GPT-4o, GPT-4.1, o-series) for a width x height image:
// detail "low": 85; "high" (and "auto", counted as high: an upper bound): scaled to fit in
// 2048 x 2048, then its shorter side to 768 (never up), 170 per 512-pixel tile plus 85.
long image_tokens(int width, int height, const std::string& detail);
// The width and height of a PNG or JPEG from its header; {0, 0} when it is neither.
std::pair<int, int> image_dimensions(const std::string& bytes);

enum class CacheMode { kUse, kOff, kRefresh };  // kRefresh: ignore hits, store new answers

struct CacheOptions {
  std::filesystem::path path;  // SQLite file, created 0600; empty = no cache
  CacheMode mode = CacheMode::kUse;
};

// One piece of a message: text, or an image file (re-encoded when sent).
struct ContentPart {
  std::string text;
  std::filesystem::path image;
  bool is_image() const { return !image.empty(); }
};

struct Message {
  std::string role;  // "system" or "user"
  std::vector<ContentPart> content;
};

struct ChatRequest {
  std::vector<Message> messages;
  std::optional<nlohmann::json> response_format;  // e.g. {"type": "json_schema", ...}
  // Which repeated sample this is (run --samples): sample i > 0 is sent seed + i when a
  // seed is set, and its cache key holds i; sample 0 is the request as without samples.
  int sample = 0;
  int image_count() const;
};

struct Usage {
  long prompt_tokens = 0;  // all of them, cached ones included
  long completion_tokens = 0;
  long cached_prompt_tokens = 0;  // usage.prompt_tokens_details.cached_tokens; 0 if absent
  // usage.completion_tokens_details.reasoning_tokens; 0 if absent. OpenAI counts them in
  // completion_tokens already (billed as output), so they are never added to it.
  long reasoning_tokens = 0;
};

struct ChatResult {
  bool ok = false;
  std::string text;           // the answer's message content
  std::string finish_reason;  // "stop", "length", ...
  Usage usage;
  // The response's "model" (which model answered, e.g. a dated snapshot of the one asked
  // for, or the file a local server loaded); empty when the server does not say.
  std::string served_model;
  std::string system_fingerprint;  // the response's system_fingerprint, when present
  // List price of this answer (also for cache hits): the price of served_model when the
  // table has it; else, when served_model is empty or starts with the requested model's
  // name (a dated snapshot), the requested model's price; else unknown.
  double cost_usd = 0;
  bool cost_known = false;  // a price applied (see cost_usd)
  bool cached = false;      // served from the response cache
  // Batch mode (VlmClient::set_batch_answers): answered from a batch's output or error
  // file (batch_id names the batch), or deferred: not in the cache nor in the answers, so
  // recorded for the next batch and not sent (ok == false, nothing to write).
  bool batch = false;
  std::string batch_id;
  bool deferred = false;
  // Not sent: the cost cap (EndpointOptions::max_cost_usd) was reached (ok == false).
  bool cost_capped = false;
  // Seconds. latency_s: the model latency of the attempt that answered (request sent to
  // last byte), 0 for cache hits and failures. elapsed_s: wall time inside complete(),
  // rate-limit waits, retries and backoff included; set on every path (answer, error,
  // cancellation, cache hit).
  double latency_s = 0;
  double elapsed_s = 0;
  int attempts = 0;          // HTTP attempts made (0 for cache hits)
  int http_status = 0;       // of the last attempt
  std::string request_hash;  // SHA-256 of the canonical request (the cache key)
  std::string error;         // why it failed (ok == false); never contains the key
  // The answer was cut by max_tokens. It is still an answer (ok), but it is not cached,
  // so that asking again (with a larger --max-tokens, say) reaches the model.
  bool truncated() const { return finish_reason == "length"; }
};

// What check_endpoint found.
// One answer of a Batch API output or error file (or of a vLLM run-batch output file),
// joined to its request on custom_id (the request hash).
struct BatchAnswer {
  std::string batch_id;  // the batch, or "import:<file>"
  int status_code = 0;   // response.status_code; 0: the line has no response, only an error
  std::string body;      // response.body as JSON text
  std::string error;     // the line's error object as "code: message" (status_code 0)
};

// What another endpoint of the API (Files, Batches) answered.
struct ApiResponse {
  bool ok = false;      // an HTTP 200 with a body
  int http_status = 0;  // 0: no HTTP response
  std::string body;     // as received
  std::string error;    // why not ok; never contains the key
};

struct EndpointCheck {
  bool ok = false;
  int http_status = 0;  // of the last request
  std::string how;      // "GET /models" or "one-token completion"
  // The ids GET /models listed (may be empty); after the completion fallback, the
  // model that answered it, when the server said.
  std::vector<std::string> models;
  std::string error;   // why not ok; never contains the key
  double seconds = 0;  // wall time of the check
};

class VlmClient {
 public:
  // `work_dir` holds re-encoded images (content-addressed). Throws std::invalid_argument
  // on unusable options (no base URL or model, bad image format, ...).
  VlmClient(EndpointOptions endpoint, CacheOptions cache, std::filesystem::path work_dir);
  ~VlmClient();
  VlmClient(const VlmClient&) = delete;
  VlmClient& operator=(const VlmClient&) = delete;

  // Sends the request (or answers it from the cache). Never throws for API or network
  // failures: they come back as ok == false with the reason. Throws std::runtime_error for
  // local problems (an image file that cannot be read or decoded).
  ChatResult complete(const ChatRequest& request);

  // A quick pre-flight check that the endpoint answers and takes the key, before a run.
  // GET {base_url}/models with the same credentials (Azure: straight to the completion);
  // a 404/405 or a 200 that is not JSON falls back to one tiny completion ("Reply with
  // OK.", max_tokens 1, never cached). No retries: connection refused comes back at once;
  // each request is bounded by the connect timeout and ~15 s in all. Never throws for
  // API or network failures.
  EndpointCheck check_endpoint();

  // The SHA-256 of the canonical request, without sending it.
  std::string request_hash(const ChatRequest& request);

  // Batch mode (docs/VLM.md "Batch runs"). complete() still answers from the cache; a
  // request not in it is answered from `answers` (by request hash) when they hold it, read
  // exactly as a direct HTTP answer with that status and body would be (an error line is
  // an API error with its code and message), and otherwise deferred: its body is kept for
  // take_deferred() and nothing is sent. Null: back to direct requests.
  void set_batch_answers(std::shared_ptr<const std::map<std::string, BatchAnswer>> answers);
  // The requests deferred since the last call, by request hash: the chat body a direct
  // request sends (for Azure with "model" = the deployment, which a batch line needs).
  std::map<std::string, std::string> take_deferred();
  // The url of a batch line and the endpoint of a batch: "/v1/chat/completions" (Azure:
  // "/chat/completions").
  std::string batch_endpoint() const;
  // One request to another endpoint of the API with the client's credentials, TLS and
  // timeouts, retried as completions are (429, 5xx, network errors; --max-retries).
  // `path` is under the base URL ("/files", "/batches/ID"); Azure puts it under /openai
  // with the api-version. `content_type` empty: a GET.
  ApiResponse api_request(const std::string& path, const std::string& body = "",
                          const std::string& content_type = "");

  // Makes every waiting and in-flight complete() return soon with ok == false and
  // error "cancelled". Safe to call from any thread (not from a signal handler).
  void cancel();
  bool cancelled() const;

  const EndpointOptions& options() const;

  // The cost estimate of `request` as it would be sent: its images are encoded (and kept,
  // as sending them would), nothing is sent. Throws std::runtime_error as complete() does
  // for an image that cannot be read.
  RequestEstimate estimate(const ChatRequest& request);
  // The price of `usage` for the requested model at list (batch false) or batch price (list
  // when there is no batch price); none when the price table has no price for the model.
  std::optional<double> cost(const Usage& usage, bool batch = false) const;
  // The cost cap: what this client has been billed so far (answers received, priced), and
  // whether the cap has refused a request.
  double billed_usd() const;
  bool cost_capped() const;
  // The rate limiter's record so far (RateReport).
  RateReport rate_report() const;
  // Counts `usd` as billed already (what earlier invocations of a resumed run were billed):
  // the cap is on the whole run, not on each invocation.
  void add_billed(double usd);

  // `text` with the API key replaced by "[redacted]": the exact key and, when it has 12
  // characters or more, its masked forms (its first 6 characters, then 3 or more of '.',
  // '*' or an ellipsis, then its last 4). Answers and errors come back redacted already; the
  // runner passes every string of a results line through it too.
  std::string redact(std::string text) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Re-encodes an image file as the client sends it; exposed for tests and tools.
// Returns {mime type, bytes}. Throws std::runtime_error naming the file.
std::pair<std::string, std::string> encode_image(const std::filesystem::path& path,
                                                 const ImageOptions& options);

}  // namespace rar
