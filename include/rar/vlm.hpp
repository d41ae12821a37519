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

  int concurrency = 8;  // requests in flight at once
  double rpm = 0;       // requests per minute; 0 = unlimited
  double tpm = 0;       // tokens per minute (estimated before, corrected after); 0 = unlimited

  std::map<std::string, Price> prices;  // by model name
  ImageOptions images;
};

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
