// A client for OpenAI-compatible chat-completions endpoints (OpenAI, Azure OpenAI, vLLM,
// llama.cpp's llama-server, Ollama) built for long paid benchmark runs:
//   - text + image messages; images are re-encoded (JPEG/PNG, max side, quality) and sent
//     as base64 data URLs;
//   - retries with exponential backoff and jitter on 429, 5xx, network errors and garbled
//     bodies, honouring Retry-After; a bounded number of requests in flight and optional
//     requests-per-minute / tokens-per-minute limits;
//   - a SQLite response cache keyed by the SHA-256 of the canonical request (model,
//     parameters, messages, the bytes of every image); only successes are stored, a hit is
//     marked and never reported as model latency;
//   - finish_reason, token usage and cost (from a price table) recorded per call.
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
  double top_p = 1.0;
  std::optional<long> seed;
  bool json_schema = true;  // send the request's response_format when it has one

  double timeout_s = 300;         // whole request
  double connect_timeout_s = 15;  // TCP + TLS connect
  // TLS. The server's certificate and host name are always checked, against the system's
  // CA store unless ca_bundle names a PEM file of CAs to trust instead (a private server
  // behind a company CA). insecure turns both checks off, for a self-signed test server
  // only; the client warns about it when it is made, and the run records it.
  std::string ca_bundle;
  bool insecure = false;
  int max_retries = 6;            // retries after the first attempt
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
  int image_count() const;
};

struct Usage {
  long prompt_tokens = 0;
  long completion_tokens = 0;
};

struct ChatResult {
  bool ok = false;
  std::string text;           // the answer's message content
  std::string finish_reason;  // "stop", "length", ...
  Usage usage;
  double cost_usd = 0;       // list price of this answer (also for cache hits)
  bool cost_known = false;   // the model is in the price table
  bool cached = false;       // served from the response cache
  double latency_s = 0;      // the answering attempt's model latency; 0 for cache hits
  double elapsed_s = 0;      // wall time inside complete(), waits and retries included
  int attempts = 0;          // HTTP attempts made (0 for cache hits)
  int http_status = 0;       // of the last attempt
  std::string request_hash;  // SHA-256 of the canonical request (the cache key)
  std::string error;         // why it failed (ok == false); never contains the key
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

  // The SHA-256 of the canonical request, without sending it.
  std::string request_hash(const ChatRequest& request);

  // Makes every waiting and in-flight complete() return soon with ok == false and
  // error "cancelled". Safe to call from any thread (not from a signal handler).
  void cancel();
  bool cancelled() const;

  const EndpointOptions& options() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Re-encodes an image file as the client sends it; exposed for tests and tools.
// Returns {mime type, bytes}. Throws std::runtime_error naming the file.
std::pair<std::string, std::string> encode_image(const std::filesystem::path& path,
                                                 const ImageOptions& options);

}  // namespace rar
