#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <stdexcept>
#include <thread>
#include <unordered_map>
#include <utility>

#include "cache.hpp"
#include "http.hpp"
#include "rar/log.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using vlm_detail::HttpResponse;

// An image as it is sent. Its bytes stay in the work dir's file once stored there (read
// again, and base64-encoded as they are sent, for each request that carries it), so that
// neither the images of a run nor the requests in flight are held in memory.
struct EncodedImage {
  std::string mime;
  std::string sha256;
  std::filesystem::path file;  // the stored encoding; empty: `bytes` holds it
  std::string bytes;           // only when not stored
  int width = 0, height = 0;
  std::string data() const { return file.empty() ? bytes : read_file(file); }
};
using ImagePtr = std::shared_ptr<const EncodedImage>;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// A short, printable excerpt of a server body for error messages: control characters and
// every byte above ASCII become '?', so the message is valid UTF-8 whatever was sent.
std::string excerpt(const std::string& body) {
  std::string out;
  for (char c : body.substr(0, 160)) {
    const auto u = static_cast<unsigned char>(c);
    out += u < 32 ? ' ' : u >= 0x80 ? '?' : c;
  }
  if (body.size() > 160) out += "...";
  return out;
}

std::string seconds_text(double s) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", s);
  return text;
}

// The message of an OpenAI-style error object ({"message": ...}, or anything else).
std::string error_message(const json& e) {
  if (e.is_object() && e.contains("message") && e["message"].is_string())
    return e["message"].get<std::string>();
  if (e.is_string()) return e.get<std::string>();
  return e.dump();
}

// The error message of a non-200 body: its error object's message, else an excerpt.
std::string body_message(const std::string& text) {
  json body = json::parse(text, nullptr, false);
  if (!body.is_discarded() && body.is_object() && body.contains("error"))
    return excerpt(error_message(body["error"]));
  return excerpt(text);
}

bool retryable_status(long status) { return status == 429 || status == 408 || status >= 500; }

// What one HTTP attempt amounted to.
struct Attempt {
  enum Kind { kOk, kRetryable, kFatal, kCancelled } kind = kFatal;
  std::string error;
  std::string text, finish_reason, served_model, system_fingerprint;
  Usage usage;
};

void read_usage(const json& u, Usage* usage) {
  if (!u.is_object()) return;
  if (u.contains("prompt_tokens") && u["prompt_tokens"].is_number())
    usage->prompt_tokens = u["prompt_tokens"].get<long>();
  if (u.contains("completion_tokens") && u["completion_tokens"].is_number())
    usage->completion_tokens = u["completion_tokens"].get<long>();
  usage->cached_prompt_tokens = 0;
  if (u.contains("prompt_tokens_details") && u["prompt_tokens_details"].is_object()) {
    const json& d = u["prompt_tokens_details"];
    if (d.contains("cached_tokens") && d["cached_tokens"].is_number())
      usage->cached_prompt_tokens = d["cached_tokens"].get<long>();
  }
  usage->reasoning_tokens = 0;
  if (u.contains("completion_tokens_details") && u["completion_tokens_details"].is_object()) {
    const json& d = u["completion_tokens_details"];
    if (d.contains("reasoning_tokens") && d["reasoning_tokens"].is_number())
      usage->reasoning_tokens = d["reasoning_tokens"].get<long>();
  }
}

// The text of a message's (or a delta's) content: a string, or a list of text parts.
std::string content_text(const json& content) {
  if (content.is_string()) return content.get<std::string>();
  std::string text;
  if (content.is_array())  // some servers answer with content parts
    for (const json& part : content)
      if (part.is_object() && part.value("type", "") == "text" && part.contains("text") &&
          part["text"].is_string())
        text += part["text"].get<std::string>();
  return text;
}

// model and system_fingerprint, from a completion or a stream chunk.
void read_identity(const json& body, Attempt* a) {
  if (body.contains("model") && body["model"].is_string() && !body["model"].empty())
    a->served_model = body["model"];
  if (body.contains("system_fingerprint") && body["system_fingerprint"].is_string() &&
      !body["system_fingerprint"].empty())
    a->system_fingerprint = body["system_fingerprint"];
}

// An error object inside a 200 (in a stream): retryable when its code says so.
void stream_error(const json& e, Attempt* a) {
  long code = 0;
  if (e.is_object() && e.contains("code") && e["code"].is_number_integer())
    code = e["code"].get<long>();
  bool server_side =
      e.is_object() && e.value("type", json()).is_string() && e.value("type", "") == "server_error";
  a->kind = retryable_status(code) || server_side ? Attempt::kRetryable : Attempt::kFatal;
  a->error = "API error in the stream" + (code ? " (code " + std::to_string(code) + ")" : "") +
             ": " + excerpt(error_message(e));
}

// A 200 completion body (not streamed).
void read_completion(const std::string& text, Attempt* a) {
  a->kind = Attempt::kRetryable;  // a 200 with a garbled body is a server glitch: try again
  json body = json::parse(text, nullptr, false);
  if (body.is_discarded() || !body.is_object()) {
    a->error = "HTTP 200 with a body that is not a JSON object: " + excerpt(text);
    return;
  }
  if (body.contains("error") && !body.contains("choices")) {
    a->error = "HTTP 200 with an error: " + excerpt(error_message(body["error"]));
    return;
  }
  if (!body.contains("choices") || !body["choices"].is_array() || body["choices"].empty()) {
    a->error = "HTTP 200 with no choices: " + excerpt(text);
    return;
  }
  const json& choice = body["choices"][0];
  if (!choice.is_object() || !choice.contains("message") || !choice["message"].is_object()) {
    a->error = "HTTP 200 with a choice that has no message: " + excerpt(text);
    return;
  }
  a->text = content_text(choice["message"].value("content", json()));
  if (choice.contains("finish_reason") && choice["finish_reason"].is_string())
    a->finish_reason = choice["finish_reason"].get<std::string>();
  if (body.contains("usage")) read_usage(body["usage"], &a->usage);
  read_identity(body, a);
  a->kind = Attempt::kOk;
}

// A 200 streamed body: server-sent events, one JSON chunk per event's data, then
// "data: [DONE]". Comments (":..."), blank lines and other fields (event:, id:, retry:)
// carry nothing for us.
void read_stream(const std::string& text, Attempt* a) {
  a->kind = Attempt::kRetryable;
  bool done = false, any_choice = false;
  int events = 0;
  std::string data;  // the data lines of the current event
  bool has_data = false;
  auto dispatch = [&]() -> bool {  // false: stop (an error)
    if (!has_data) return true;
    has_data = false;
    std::string payload = std::move(data);
    data.clear();
    ++events;
    if (payload == "[DONE]") {
      done = true;
      return true;
    }
    json chunk = json::parse(payload, nullptr, false);
    if (chunk.is_discarded() || !chunk.is_object()) {
      a->error = "HTTP 200 stream with an event that is not a JSON object: " + excerpt(payload);
      return false;
    }
    if (chunk.contains("error")) {
      stream_error(chunk["error"], a);
      return false;
    }
    read_identity(chunk, a);
    if (chunk.contains("usage") && chunk["usage"].is_object())
      read_usage(chunk["usage"], &a->usage);
    if (chunk.contains("choices") && chunk["choices"].is_array() && !chunk["choices"].empty()) {
      const json& choice = chunk["choices"][0];
      if (!choice.is_object()) return true;
      any_choice = true;
      if (choice.contains("delta") && choice["delta"].is_object() &&
          choice["delta"].contains("content"))
        a->text += content_text(choice["delta"]["content"]);
      if (choice.contains("finish_reason") && choice["finish_reason"].is_string())
        a->finish_reason = choice["finish_reason"].get<std::string>();
    }
    return true;
  };
  std::size_t pos = 0;
  while (pos < text.size() && !done) {
    std::size_t eol = text.find('\n', pos);
    std::string line = text.substr(pos, eol == std::string::npos ? std::string::npos : eol - pos);
    pos = eol == std::string::npos ? text.size() : eol + 1;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) {
      if (!dispatch()) return;
      continue;
    }
    if (line[0] == ':') continue;
    std::size_t colon = line.find(':');
    std::string field = line.substr(0, colon);
    if (field != "data") continue;
    std::string value = colon == std::string::npos ? "" : line.substr(colon + 1);
    if (!value.empty() && value[0] == ' ') value.erase(0, 1);
    if (has_data) data += '\n';
    data += value;
    has_data = true;
  }
  if (!done && !dispatch()) return;
  if (events == 0) {
    a->error =
        "HTTP 200 with a body that is neither a completion nor an event stream: " + excerpt(text);
    return;
  }
  if (!any_choice) {
    a->error = "HTTP 200 stream with no choices: " + excerpt(text);
    return;
  }
  if (!done && a->finish_reason.empty()) {
    a->error = "HTTP 200 stream that ended before its last chunk (no finish_reason, no [DONE])";
    return;
  }
  a->kind = Attempt::kOk;
}

Attempt classify(const HttpResponse& r, bool stream, const EndpointOptions& opt) {
  Attempt a;
  if (r.cancelled) {
    a.kind = Attempt::kCancelled;
    a.error = "cancelled";
    return a;
  }
  if (r.tls_rejected) {  // asking again will not change the certificate
    a.kind = Attempt::kFatal;
    a.error = "TLS: the server's certificate was not accepted (" + r.error +
              "); trust its CA with --ca-bundle FILE";
    return a;
  }
  if (!r.transport_ok) {
    a.kind = Attempt::kRetryable;
    if (r.timed_out && !r.connected)
      a.error = "network error: no connection within " + seconds_text(opt.connect_timeout_s) +
                " s (--connect-timeout): " + r.error;
    else if (r.timed_out && r.idle_timeout)
      a.error = "timed out: no data for " + seconds_text(opt.timeout_s) +
                " s (with --stream, --timeout is the idle time between chunks; a server that "
                "takes longer to read the prompt needs a larger one)";
    else if (r.timed_out)
      a.error = "timed out after " + seconds_text(opt.timeout_s) +
                " s (--timeout, the whole request); a generation longer than that times out "
                "on every retry: raise --timeout or use --stream, where --timeout is the "
                "idle time between chunks";
    else
      a.error = "network error: " + r.error;
    return a;
  }
  if (r.status != 200) {
    a.kind = retryable_status(r.status) ? Attempt::kRetryable : Attempt::kFatal;
    a.error = "HTTP " + std::to_string(r.status) + ": " + body_message(r.body);
    return a;
  }
  // A server may ignore "stream" and answer with one JSON document.
  std::size_t first = r.body.find_first_not_of(" \t\r\n");
  if (stream && !(first != std::string::npos && r.body[first] == '{'))
    read_stream(r.body, &a);
  else
    read_completion(r.body, &a);
  return a;
}

// The price that applies to an answer that says it came from `served` when opt.model was
// asked for: served's own price; else, when served is empty or a dated snapshot of the
// requested model ("gpt-4o-2024-08-06" for "gpt-4o"), the requested model's; else none.
std::optional<Price> price_for(const EndpointOptions& opt, const std::string& served) {
  if (!served.empty())
    if (auto it = opt.prices.find(served); it != opt.prices.end()) return it->second;
  if (served.empty() || served.rfind(opt.model, 0) == 0)
    if (auto it = opt.prices.find(opt.model); it != opt.prices.end()) return it->second;
  return std::nullopt;
}

// Reasoning tokens are billed as output tokens, and OpenAI's completion_tokens includes
// them already (CompletionUsage in its OpenAPI document: "counted in the total completion
// tokens for purposes of billing"): they are not added again. A server that reported more
// reasoning tokens than completion tokens has left them out, and is billed the larger.
double cost_of(const Price& p, const Usage& u) {
  const long output = std::max(u.completion_tokens, u.reasoning_tokens);
  long cached = std::clamp(u.cached_prompt_tokens, 0L, std::max(0L, u.prompt_tokens));
  double cached_rate = p.cached_input_per_mtok >= 0 ? p.cached_input_per_mtok : p.input_per_mtok;
  return (static_cast<double>(u.prompt_tokens - cached) * p.input_per_mtok +
          static_cast<double>(cached) * cached_rate +
          static_cast<double>(output) * p.output_per_mtok) /
         1e6;
}

}  // namespace

int ChatRequest::image_count() const {
  int n = 0;
  for (const Message& m : messages)
    for (const ContentPart& p : m.content) n += p.is_image() ? 1 : 0;
  return n;
}

// What differs between the HTTP dialects of OpenAI-compatible endpoints, in one place: a
// new dialect (wire format) is one entry here and the flag that picks it.
struct Dialect {
  const char* name;
  // The chat-completions URL for `base` (no trailing slash).
  std::string (*completions_url)(const EndpointOptions& o, const std::string& base);
  const char* key_header;  // prefix of the header that carries the API key
  bool model_in_body;      // the deployment in the URL names the model instead
  bool lists_models;       // GET {base}/models answers (the pre-flight's first try)
  // The URL of another endpoint (Files, Batches: "/files", "/batches/ID") for `base`.
  std::string (*api_url)(const EndpointOptions& o, const std::string& base,
                         const std::string& path);
  const char* batch_endpoint;  // a batch line's url and a batch's endpoint
};

std::string deployment_of(const EndpointOptions& o) {
  return o.azure_deployment.empty() ? o.model : o.azure_deployment;
}

const Dialect kOpenAi{
    "openai",
    [](const EndpointOptions&, const std::string& base) { return base + "/chat/completions"; },
    "Authorization: Bearer ",
    true,
    true,
    [](const EndpointOptions&, const std::string& base, const std::string& path) {
      return base + path;
    },
    "/v1/chat/completions"};
const Dialect kAzure{
    "azure",
    [](const EndpointOptions& o, const std::string& base) {
      return base + "/openai/deployments/" + deployment_of(o) +
             "/chat/completions?api-version=" + o.azure_api_version;
    },
    "api-key: ",
    false,
    false,
    [](const EndpointOptions& o, const std::string& base, const std::string& path) {
      return base + "/openai" + path + (path.find('?') == std::string::npos ? "?" : "&") +
             "api-version=" + o.azure_api_version;
    },
    "/chat/completions"};

const Dialect& dialect_of(const EndpointOptions& o) { return o.azure ? kAzure : kOpenAi; }

namespace {

// The key and, for a key of 12 characters or more, the masked forms servers echo in their
// errors ("Incorrect API key provided: sk-abc...wxyz", or with asterisks): its first 6
// characters, 3 or more of '.', '*' or U+2026, and its last 4.
std::string redact_key(std::string s, const std::string& key) {
  if (key.size() < 4) return s;
  static const std::string kRedacted = "[redacted]";
  for (std::size_t p = 0; (p = s.find(key, p)) != std::string::npos; p += kRedacted.size())
    s.replace(p, key.size(), kRedacted);
  if (key.size() < 12) return s;
  const std::string head = key.substr(0, 6), tail = key.substr(key.size() - 4);
  for (std::size_t p = 0; (p = s.find(head, p)) != std::string::npos;) {
    std::size_t q = p + head.size(), dots = 0;
    while (q < s.size()) {
      if (s[q] == '.' || s[q] == '*') {
        ++q;
        ++dots;
      } else if (s.compare(q, 3, "\xE2\x80\xA6") == 0) {  // an ellipsis
        q += 3;
        dots += 3;
      } else {
        break;
      }
    }
    if (dots >= 3 && s.compare(q, tail.size(), tail) == 0) {
      s.replace(p, q + tail.size() - p, kRedacted);
      p += kRedacted.size();
    } else {
      p += 1;
    }
  }
  return s;
}

}  // namespace

struct VlmClient::Impl {
  EndpointOptions opt;
  CacheOptions cache_opt;
  std::unique_ptr<vlm_detail::ResponseCache> cache;
  // The cache is an optimisation: a read or write that fails is warned about once (with
  // the reason) and the request goes on; an answer received (and paid for) is never
  // thrown away because it could not be stored.
  std::atomic<bool> cache_read_warned{false}, cache_write_warned{false};
  std::filesystem::path image_dir;
  std::string api_key;  // from the environment; memory only
  std::atomic<bool> cancel{false};

  std::mutex mu;  // guards everything below
  std::condition_variable cv;
  int in_flight = 0;
  struct Sent {
    Clock::time_point at;
    long tokens;
    long id;
  };
  std::deque<Sent> window;  // requests of the last minute, for the RPM/TPM limits
  long next_id = 0;
  // The rate limits: the adaptive limit (a real, floored), when it was last cut, the model
  // latency (the cut's cooldown), a pause a Retry-After asked for, the server's remaining
  // budget (x-ratelimit-*; -1: unknown) with what was sent since it said so, and the report.
  Clock::time_point made = Clock::now();
  double window_limit = 1;
  Clock::time_point last_cut{}, paused_until{};
  double latency_ewma_s = 1;
  long rl_requests = -1, rl_tokens = -1, rl_requests_sent = 0, rl_tokens_sent = 0;
  Clock::time_point rl_requests_reset{}, rl_tokens_reset{};
  RateReport report;
  int limit() const;                 // mu held
  void note_limit(const char* why);  // mu held
  void feedback(const HttpResponse& r, bool ok);
  // The cost cap: billed answers, the estimated cost of the requests in flight, and
  // whether a request was refused.
  double billed_usd = 0, reserved_usd = 0;
  bool capped = false;
  std::mt19937_64 rng{std::random_device{}()};

  std::mutex images_mu;
  std::unordered_map<std::string, ImagePtr> images;  // by content key (Impl::image)

  std::mutex batch_mu;  // guards the two below
  std::shared_ptr<const std::map<std::string, BatchAnswer>> batch_answers;
  std::map<std::string, std::string> deferred;  // request hash -> wire body
  std::atomic<bool> batch_price_warned{false};

  // Replaces every occurrence of the key, so that no error can carry it.
  std::string redact(std::string s) const { return redact_key(std::move(s), api_key); }

  ImagePtr image(const std::filesystem::path& path);
  // The body as hashed for the cache key (images by their SHA-256), as sent whole (images
  // inline), or as sent in pieces (stored images as markers that wire_request replaces by
  // their files).
  enum Wire { kKey = 0, kInline, kStreamed };
  json canonical(const ChatRequest& req, const std::vector<ImagePtr>& imgs, Wire wire) const;
  std::string image_marker(std::size_t index) const {
    return "rar-image-" + marker_nonce + "-" + std::to_string(index);
  }
  std::string marker_nonce = std::to_string(std::random_device{}());
  // The chat-completions POST of `req`, its images read from their files as it is sent.
  vlm_detail::HttpRequest wire_request(const ChatRequest& req,
                                       const std::vector<ImagePtr>& imgs) const;
  long estimate_tokens(const ChatRequest& req) const;
  RequestEstimate estimate(const ChatRequest& req, const std::vector<ImagePtr>& imgs) const;
  // The cap's check before an attempt is sent: kCapped when the billed sum has reached the
  // cap; a request waits while billed + the reservations in flight are at the cap (until an
  // answer's real cost replaces its reservation); kSend: `usd` is reserved until
  // unreserve().
  enum { kSend, kCapped, kCancelled };
  int reserve(double usd);
  void unreserve(double usd, double billed);
  bool acquire(long tokens, long* id);  // false when cancelled
  void release(long id, long actual_tokens);
  bool sleep_for(double seconds);  // false when cancelled
  double backoff(int retry, double retry_after);
  std::string base() const;  // base_url without trailing slashes
  // A request to `url` with the credentials and TLS settings.
  vlm_detail::HttpRequest http_request_to(std::string url) const;
  // The chat-completions POST of `body`.
  vlm_detail::HttpRequest http_request(const std::string& body) const;
  // Why an endpoint check's request got no HTTP response.
  std::string transport_problem(const HttpResponse& r, const std::string& url,
                                const std::string& what) const;
  std::string key_problem(long status, const std::string& body) const;
};

ImagePtr VlmClient::Impl::image(const std::filesystem::path& path) {
  std::error_code ec;
  (void)std::filesystem::file_size(path, ec);  // only for its error: the message tests pin
  if (ec) throw std::runtime_error("cannot read image " + path.string() + ": " + ec.message());
  const std::string source = read_file(path);
  // Encoded images are addressed by the content of their input and the encoding options,
  // never by the file's path or timestamps: the same bytes anywhere share one encoding, and
  // changed bytes never reuse a stale one. Hashing the source is cheap next to re-encoding.
  const ImageOptions& io = opt.images;
  const std::string source_hash = sha256_hex(source);
  std::string key = sha256_hex(source_hash + "\n" + io.format + "\n" + std::to_string(io.max_side) +
                               "\n" + std::to_string(io.quality));
  {
    std::lock_guard lock(images_mu);
    if (auto it = images.find(key); it != images.end()) return it->second;
  }
  // Re-encoding is the slow part of building a request, so encoded images are kept in the
  // work dir under that key.
  std::string ext = io.format == "png" ? ".png" : ".jpg";
  auto stored = image_dir / (key + ext);
  auto img = std::make_shared<EncodedImage>();
  img->mime = io.format == "png" ? "image/png" : "image/jpeg";
  if (std::filesystem::exists(stored, ec)) {
    img->bytes = read_file(stored);
    img->sha256 = sha256_hex(img->bytes);
  } else {
    img->bytes = encode_image(path, io).second;
    img->sha256 = sha256_hex(img->bytes);
    std::tie(img->width, img->height) = image_dimensions(img->bytes);
    // encode_image reads the file again: when it changed in between, the encoding is of
    // other bytes than the key says, so it is sent (its own hash names it in the request)
    // but neither stored nor kept.
    if (sha256_file(path) != source_hash) return img;
    write_file_atomic(stored, img->bytes);
  }
  std::tie(img->width, img->height) = image_dimensions(img->bytes);
  img->file = stored;
  std::string().swap(img->bytes);
  std::lock_guard lock(images_mu);
  return images.emplace(key, img).first->second;
}

// The request body. With wire == false images are named by the SHA-256 of their bytes
// instead of carrying them: that form is hashed for the cache key.
json VlmClient::Impl::canonical(const ChatRequest& req, const std::vector<ImagePtr>& imgs,
                                Wire wire) const {
  json body;
  if (!wire || dialect_of(opt).model_in_body) body["model"] = opt.model;
  body["temperature"] = opt.temperature;
  body[wire ? opt.max_tokens_field : std::string("max_tokens")] = opt.max_tokens;
  body["top_p"] = opt.top_p;
  if (opt.seed) body["seed"] = *opt.seed + req.sample;
  if (!wire && req.sample > 0) body["sample"] = req.sample;  // sample 0 keeps its old key
  if (!opt.reasoning_effort.empty()) body["reasoning_effort"] = opt.reasoning_effort;
  if (opt.json_schema && req.response_format) body["response_format"] = *req.response_format;
  json messages = json::array();
  std::size_t next_image = 0;
  for (const Message& m : req.messages) {
    json msg{{"role", m.role}};
    if (m.content.size() == 1 && !m.content[0].is_image()) {
      msg["content"] = m.content[0].text;  // plain string: accepted by every server
    } else {
      json parts = json::array();
      for (const ContentPart& p : m.content) {
        if (!p.is_image()) {
          parts.push_back({{"type", "text"}, {"text", p.text}});
          continue;
        }
        const EncodedImage& img = *imgs[next_image++];
        std::string url =
            wire == kInline ? "data:" + img.mime + ";base64," + base64_encode(img.data())
            : wire == kStreamed
                ? (img.file.empty() ? "data:" + img.mime + ";base64," + base64_encode(img.bytes)
                                    : image_marker(next_image - 1))
                : img.mime + ";sha256," + img.sha256;
        parts.push_back(
            {{"type", "image_url"}, {"image_url", {{"url", url}, {"detail", opt.images.detail}}}});
      }
      msg["content"] = std::move(parts);
    }
    messages.push_back(std::move(msg));
  }
  body["messages"] = std::move(messages);
  // How the answer travels is not part of the question: the cache key is the same with
  // and without streaming.
  if (wire && opt.stream) {
    body["stream"] = true;
    body["stream_options"] = {{"include_usage", true}};
  }
  return body;
}

long VlmClient::Impl::estimate_tokens(const ChatRequest& req) const {
  long chars = 0;
  for (const Message& m : req.messages)
    for (const ContentPart& p : m.content) chars += static_cast<long>(p.text.size());
  // ~4 characters per token; a high-detail image costs up to ~765 tokens on OpenAI.
  return chars / 4 + 765L * req.image_count() + opt.max_tokens / 4;
}

RequestEstimate VlmClient::Impl::estimate(const ChatRequest& req,
                                          const std::vector<ImagePtr>& imgs) const {
  RequestEstimate e;
  e.requests = 1;
  long chars = 0;
  std::size_t next_image = 0;
  for (const Message& m : req.messages) {
    e.text_tokens += 3;  // per message (role, separators)
    for (const ContentPart& p : m.content) {
      if (!p.is_image()) {
        chars += static_cast<long>(p.text.size());
        continue;
      }
      const EncodedImage& img = *imgs[next_image++];
      e.image_tokens += image_tokens(img.width, img.height, opt.images.detail);
      ++e.images;
    }
  }
  if (opt.json_schema && req.response_format)
    chars += static_cast<long>(req.response_format->dump().size());
  e.text_tokens += 3 + (chars + 3) / 4;  // 3 prime the answer
  return e;
}

int VlmClient::Impl::reserve(double usd) {
  if (opt.max_cost_usd <= 0) return kSend;
  std::unique_lock lock(mu);
  while (true) {
    if (cancel) return kCancelled;
    if (capped || billed_usd >= opt.max_cost_usd) {
      capped = true;
      return kCapped;
    }
    // Below the cap with what is in flight, or nothing in flight: send. Else wait for an
    // answer in flight, whose real cost then replaces its reservation.
    if (billed_usd + reserved_usd < opt.max_cost_usd || reserved_usd <= 0) {
      reserved_usd += usd;
      return kSend;
    }
    cv.wait(lock);
  }
}

void VlmClient::Impl::unreserve(double usd, double billed) {
  {
    std::lock_guard lock(mu);
    if (opt.max_cost_usd > 0) reserved_usd = std::max(0.0, reserved_usd - usd);
    billed_usd += billed;
  }
  cv.notify_all();
}

vlm_detail::HttpRequest VlmClient::Impl::wire_request(const ChatRequest& req,
                                                      const std::vector<ImagePtr>& imgs) const {
  const std::string text = canonical(req, imgs, kStreamed).dump();
  vlm_detail::HttpRequest r = http_request("");
  // The markers of stored images, in order, become their files' base64.
  std::size_t pos = 0;
  for (std::size_t i = 0; i < imgs.size(); ++i) {
    if (imgs[i]->file.empty()) continue;
    const std::string marker = image_marker(i);
    const std::size_t at = text.find(marker, pos);
    if (at == std::string::npos) continue;
    r.pieces.push_back({text.substr(pos, at - pos) + "data:" + imgs[i]->mime + ";base64,", ""});
    r.pieces.push_back({"", imgs[i]->file.string()});
    pos = at + marker.size();
  }
  if (r.pieces.empty())
    r.body = text;
  else
    r.pieces.push_back({text.substr(pos), ""});
  return r;
}

int VlmClient::Impl::limit() const {
  if (!opt.adaptive) return std::max(1, opt.concurrency);
  return std::clamp(static_cast<int>(std::floor(window_limit)), std::max(1, opt.concurrency_min),
                    std::max(1, opt.concurrency_max));
}

void VlmClient::Impl::note_limit(const char* why) {  // mu held
  const int now = limit();
  report.lowest = std::min(report.lowest, now);
  report.highest = std::max(report.highest, now);
  if (!report.history.empty() && report.history.back().concurrency == now) return;
  if (report.history.size() >= 1000) {
    report.history_truncated = true;
    return;
  }
  report.history.push_back({seconds_since(made), now, why});
}

bool VlmClient::Impl::acquire(long tokens, long* id) {
  std::unique_lock lock(mu);
  const char* waiting_for = nullptr;  // the limit that held this request last
  auto waited_from = Clock::now();
  auto account = [&] {
    const auto now = Clock::now();
    if (waiting_for)
      report.wait_s[waiting_for] += std::chrono::duration<double>(now - waited_from).count();
    waited_from = now;
  };
  while (true) {
    if (cancel) {
      account();
      return false;
    }
    auto now = Clock::now();
    while (!window.empty() && now - window.front().at >= std::chrono::seconds(60))
      window.pop_front();
    long used = 0;
    for (const Sent& s : window) used += s.tokens;
    // The server's own budget (x-ratelimit-*), until it resets; then unknown again.
    if (rl_requests >= 0 && now >= rl_requests_reset) rl_requests = -1;
    if (rl_tokens >= 0 && now >= rl_tokens_reset) rl_tokens = -1;
    const char* blocked = nullptr;
    Clock::time_point until{};
    if (opt.adaptive && now < paused_until) {
      blocked = "retry-after", until = paused_until;
    } else if (opt.adaptive && rl_requests >= 0 && rl_requests_sent >= rl_requests) {
      blocked = "x-ratelimit-requests", until = rl_requests_reset;
    } else if (opt.adaptive && rl_tokens >= 0 && rl_tokens_sent > 0 &&
               rl_tokens_sent + tokens > rl_tokens) {
      blocked = "x-ratelimit-tokens", until = rl_tokens_reset;
    } else if (in_flight >= limit()) {
      blocked = "concurrency";
    } else if (opt.rpm > 0 && static_cast<double>(window.size()) >= opt.rpm) {
      blocked = "rpm", until = window.front().at + std::chrono::seconds(60);
    } else if (opt.tpm > 0 && !window.empty() && static_cast<double>(used + tokens) > opt.tpm) {
      blocked = "tpm", until = window.front().at + std::chrono::seconds(60);
    }
    if (!blocked) {
      account();
      ++in_flight;
      *id = next_id++;
      ++rl_requests_sent;
      rl_tokens_sent += tokens;
      if (opt.rpm > 0 || opt.tpm > 0) window.push_back({now, tokens, *id});
      return true;
    }
    account();
    waiting_for = blocked;
    if (until != Clock::time_point{})
      cv.wait_until(lock, until);
    else
      cv.wait(lock);
  }
}

void VlmClient::Impl::release(long id, long actual_tokens) {
  {
    std::lock_guard lock(mu);
    --in_flight;
    for (Sent& s : window)
      if (s.id == id && actual_tokens > 0) s.tokens = actual_tokens;
  }
  cv.notify_all();
}

void VlmClient::Impl::feedback(const HttpResponse& r, bool ok) {
  {
    std::lock_guard lock(mu);
    const auto now = Clock::now();
    const bool limited = r.status == 429 || (r.retry_after_s >= 0 && r.status != 200);
    report.status_429 += r.status == 429;
    report.retry_afters += r.retry_after_s >= 0 && r.status != 200;
    if (ok) ++report.answers;
    if (r.ratelimit_remaining_requests >= 0) {
      rl_requests = r.ratelimit_remaining_requests;
      rl_requests_sent = 0;
      rl_requests_reset =
          now + std::chrono::duration_cast<Clock::duration>(
                    std::chrono::duration<double>(std::max(0.0, r.ratelimit_reset_requests_s)));
    }
    if (r.ratelimit_remaining_tokens >= 0) {
      rl_tokens = r.ratelimit_remaining_tokens;
      rl_tokens_sent = 0;
      rl_tokens_reset =
          now + std::chrono::duration_cast<Clock::duration>(
                    std::chrono::duration<double>(std::max(0.0, r.ratelimit_reset_tokens_s)));
    }
    if (opt.adaptive) {
      if (limited) {
        // Multiplicative decrease, once per cooldown (one model latency: the requests in
        // flight when the server said stop all hear it, and count once).
        const double cooldown = std::clamp(latency_ewma_s, 0.2, 30.0);
        if (report.cuts == 0 || seconds_since(last_cut) >= cooldown) {
          window_limit = std::max<double>(opt.concurrency_min, window_limit / 2);
          last_cut = now;
          ++report.cuts;
          note_limit(r.retry_after_s >= 0 ? "retry-after" : "429");
          // The Retry-After of the answer that cut pauses every new request; the 429s of
          // the requests already in flight then neither cut again nor pause longer.
          if (r.retry_after_s >= 0)
            paused_until = std::max(
                paused_until,
                now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                          std::min(r.retry_after_s, opt.retry_after_max_s))));
        }
      } else if (ok) {
        // Additive increase: +1 per round of answers at the current limit.
        latency_ewma_s = report.answers == 1 ? r.seconds : 0.8 * latency_ewma_s + 0.2 * r.seconds;
        window_limit =
            std::min<double>(opt.concurrency_max, window_limit + 1.0 / std::max(1.0, window_limit));
        note_limit("answers");
      }
    }
  }
  cv.notify_all();
}

bool VlmClient::Impl::sleep_for(double seconds) {
  std::unique_lock lock(mu);
  auto until = Clock::now() +
               std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  cv.wait_until(lock, until, [&] { return cancel.load(); });
  return !cancel;
}

// Exponential backoff with "equal jitter" (half fixed, half random); a server's
// Retry-After is honoured when it asks for longer.
double VlmClient::Impl::backoff(int retry, double retry_after) {
  double cap = std::min(opt.backoff_max_s, opt.backoff_initial_s * std::pow(2.0, retry));
  double jitter;
  {
    std::lock_guard lock(mu);
    jitter = std::uniform_real_distribution<double>(0.0, cap / 2)(rng);
  }
  double delay = cap / 2 + jitter;
  if (retry_after >= 0) delay = std::max(delay, std::min(retry_after, opt.retry_after_max_s));
  return delay;
}

std::string VlmClient::Impl::base() const {
  std::string b = opt.base_url;
  while (!b.empty() && b.back() == '/') b.pop_back();
  return b;
}

vlm_detail::HttpRequest VlmClient::Impl::http_request_to(std::string url) const {
  vlm_detail::HttpRequest r;
  r.url = std::move(url);
  if (!api_key.empty()) r.headers.push_back(dialect_of(opt).key_header + api_key);
  r.timeout_s = opt.timeout_s;
  r.connect_timeout_s = opt.connect_timeout_s;
  r.ca_bundle = opt.ca_bundle;
  r.verify_tls = !opt.insecure;
  return r;
}

vlm_detail::HttpRequest VlmClient::Impl::http_request(const std::string& body) const {
  std::string url = dialect_of(opt).completions_url(opt, base());
  vlm_detail::HttpRequest r = http_request_to(std::move(url));
  r.headers.push_back("Content-Type: application/json");
  r.headers.push_back("Expect:");  // no 100-continue round trip for large bodies
  if (opt.stream) r.headers.push_back("Accept: text/event-stream");
  r.body = body;
  r.idle_timeout = opt.stream;
  return r;
}

std::string VlmClient::Impl::transport_problem(const HttpResponse& r, const std::string& url,
                                               const std::string& what) const {
  if (r.cancelled) return "cancelled";
  if (r.tls_rejected)
    return "TLS: the server's certificate was not accepted (" + r.error +
           "); trust its CA with --ca-bundle FILE";
  if (r.connected)
    return what + " got no complete answer from " + url + ": " + r.error +
           (r.timed_out ? " (the check waits at most ~15 s)" : "");
  return "cannot connect to " + url + ": " + r.error +
         "; is the server running and --base-url right?";
}

std::string VlmClient::Impl::key_problem(long status, const std::string& body) const {
  std::string head = "HTTP " + std::to_string(status) + "): " + body_message(body);
  if (!api_key.empty())
    return "the server rejected the API key (" + head + "; check --api-key-env " + opt.api_key_env +
           " (the variable that holds the key)";
  if (opt.api_key_env.empty())
    return "the server wants an API key and none was sent (" + head +
           "; name the environment variable that holds it with --api-key-env VAR";
  return "the server wants an API key and none was sent (" + head + "; the variable " +
         opt.api_key_env + " named by --api-key-env is not set";
}

VlmClient::VlmClient(EndpointOptions endpoint, CacheOptions cache, std::filesystem::path work_dir)
    : impl_(std::make_unique<Impl>()) {
  if (endpoint.base_url.empty()) throw std::invalid_argument("no VLM endpoint (--base-url)");
  if (endpoint.model.empty()) throw std::invalid_argument("no model (--model)");
  if (endpoint.images.format != "jpeg" && endpoint.images.format != "png")
    throw std::invalid_argument("--image-format must be jpeg or png, not '" +
                                endpoint.images.format + "'");
  if (endpoint.images.quality < 1 || endpoint.images.quality > 100)
    throw std::invalid_argument("--image-quality must be in 1..100");
  if (endpoint.images.detail != "low" && endpoint.images.detail != "high" &&
      endpoint.images.detail != "auto")
    throw std::invalid_argument("--detail must be low, high or auto");
  if (endpoint.concurrency < 1) throw std::invalid_argument("--concurrency must be >= 1");
  if (endpoint.max_cost_usd > 0 && !price_for(endpoint, ""))
    throw std::invalid_argument("--max-cost needs the price of " + endpoint.model +
                                " (a [prices.\"" + endpoint.model + "\"] table in --config)");
  if (!endpoint.reasoning_effort.empty() && endpoint.reasoning_effort != "low" &&
      endpoint.reasoning_effort != "medium" && endpoint.reasoning_effort != "high")
    throw std::invalid_argument("--reasoning-effort must be low, medium or high");
  if (endpoint.max_tokens_field != "max_tokens" &&
      endpoint.max_tokens_field != "max_completion_tokens")
    throw std::invalid_argument("--max-tokens-field must be max_tokens or max_completion_tokens");
  if (!endpoint.ca_bundle.empty() && !std::filesystem::is_regular_file(endpoint.ca_bundle))
    throw std::invalid_argument("--ca-bundle " + endpoint.ca_bundle + ": no such file");
  if (endpoint.insecure)
    rar::log::warn(
        "--insecure: TLS certificates and host names of {} are NOT verified; anyone on "
        "the path can read the API key and the answers",
        endpoint.base_url);
  if (!endpoint.api_key_env.empty()) {
    const char* key = std::getenv(endpoint.api_key_env.c_str());
    if (key && *key)
      impl_->api_key = key;
    else
      rar::log::warn("environment variable {} is not set: requests carry no API key",
                     endpoint.api_key_env);
  }
  if (endpoint.adaptive &&
      !(1 <= endpoint.concurrency_min && endpoint.concurrency_min <= endpoint.concurrency &&
        endpoint.concurrency <= endpoint.concurrency_max))
    throw std::invalid_argument("--concurrency auto:START:MIN:MAX needs 1 <= MIN <= START <= MAX");
  impl_->opt = std::move(endpoint);
  impl_->window_limit = impl_->opt.concurrency;
  RateReport& rep = impl_->report;
  rep.adaptive = impl_->opt.adaptive;
  rep.start = rep.lowest = rep.highest = impl_->opt.concurrency;
  rep.min = impl_->opt.adaptive ? impl_->opt.concurrency_min : impl_->opt.concurrency;
  rep.max = impl_->opt.adaptive ? impl_->opt.concurrency_max : impl_->opt.concurrency;
  rep.history.push_back({0, impl_->opt.concurrency, "start"});
  impl_->cache_opt = cache;
  impl_->image_dir = work_dir / "vlm-images";
  if (cache.mode != CacheMode::kOff && !cache.path.empty())
    impl_->cache = std::make_unique<vlm_detail::ResponseCache>(cache.path);
}

VlmClient::~VlmClient() = default;

RequestEstimate& RequestEstimate::operator+=(const RequestEstimate& o) {
  requests += o.requests;
  images += o.images;
  text_tokens += o.text_tokens;
  image_tokens += o.image_tokens;
  completion_tokens += o.completion_tokens;
  return *this;
}

long image_tokens(int width, int height, const std::string& detail) {
  if (detail == "low") return 85;
  if (width <= 0 || height <= 0) return 85;
  double w = width, h = height;
  if (std::max(w, h) > 2048) {  // fit in 2048 x 2048
    const double f = 2048 / std::max(w, h);
    w *= f;
    h *= f;
  }
  if (std::min(w, h) > 768) {  // the shorter side to 768
    const double f = 768 / std::min(w, h);
    w *= f;
    h *= f;
  }
  const long tiles = static_cast<long>(std::ceil(w / 512)) * static_cast<long>(std::ceil(h / 512));
  return 170 * tiles + 85;
}

std::pair<int, int> image_dimensions(const std::string& b) {
  auto u = [&](std::size_t i) { return static_cast<unsigned>(static_cast<unsigned char>(b[i])); };
  if (b.size() >= 24 && b.compare(0, 8, "\x89PNG\r\n\x1a\n") == 0)
    return {static_cast<int>(u(16) << 24 | u(17) << 16 | u(18) << 8 | u(19)),
            static_cast<int>(u(20) << 24 | u(21) << 16 | u(22) << 8 | u(23))};
  if (b.size() < 4 || u(0) != 0xFF || u(1) != 0xD8) return {0, 0};
  for (std::size_t i = 2; i + 9 < b.size();) {
    if (u(i) != 0xFF) return {0, 0};
    const unsigned marker = u(i + 1);
    if (marker == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    const std::size_t len = u(i + 2) << 8 | u(i + 3);
    // SOF0..SOF15 but DHT (C4), JPG (C8) and DAC (CC): height, then width.
    if (marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC)
      return {static_cast<int>(u(i + 7) << 8 | u(i + 8)),
              static_cast<int>(u(i + 5) << 8 | u(i + 6))};
    i += 2 + len;
  }
  return {0, 0};
}

RequestEstimate VlmClient::estimate(const ChatRequest& request) {
  std::vector<ImagePtr> imgs;
  for (const Message& m : request.messages)
    for (const ContentPart& p : m.content)
      if (p.is_image()) imgs.push_back(impl_->image(p.image));
  return impl_->estimate(request, imgs);
}

std::optional<double> VlmClient::cost(const Usage& usage, bool batch) const {
  auto p = price_for(impl_->opt, "");
  if (!p) return std::nullopt;
  if (batch && p->batch_input_per_mtok >= 0 && p->batch_output_per_mtok >= 0)
    return cost_of(Price{p->batch_input_per_mtok, p->batch_output_per_mtok}, usage);
  return cost_of(*p, usage);
}

double VlmClient::billed_usd() const {
  std::lock_guard lock(impl_->mu);
  return impl_->billed_usd;
}

RateReport VlmClient::rate_report() const {
  std::lock_guard lock(impl_->mu);
  RateReport r = impl_->report;
  r.final = impl_->limit();
  double longest = 0.05;  // seconds; less than that is no limit at all
  for (const auto& [limit, seconds] : r.wait_s)
    if (seconds > longest) longest = seconds, r.bound = limit;
  return r;
}

nlohmann::json RateReport::to_json() const {
  json history_json = json::array();
  for (const RateChange& c : history)
    history_json.push_back(
        {{"t_s", std::round(c.t_s * 1000) / 1000}, {"concurrency", c.concurrency}, {"why", c.why}});
  json waits = json::object();
  for (const auto& [limit, seconds] : wait_s) waits[limit] = std::round(seconds * 1000) / 1000;
  return {{"adaptive", adaptive},
          {"start", start},
          {"min", min},
          {"max", max},
          {"final", final},
          {"lowest", lowest},
          {"highest", highest},
          {"answers", answers},
          {"status_429", status_429},
          {"retry_afters", retry_afters},
          {"cuts", cuts},
          {"history", std::move(history_json)},
          {"history_truncated", history_truncated},
          {"wait_s", std::move(waits)},
          {"bound", bound}};
}

std::string RateReport::text() const {
  std::string s =
      adaptive ? fmt::format(
                     "rate: adaptive concurrency {} -> {} (lowest {}, highest {}, range {}..{}); ",
                     start, final, lowest, highest, min, max)
               : fmt::format("rate: concurrency {}; ", start);
  s += fmt::format("{} answers, {} HTTP 429 ({} with Retry-After){}; ", answers, status_429,
                   retry_afters, adaptive ? fmt::format(", {} cuts", cuts) : "");
  if (bound == "none")
    return s + "no request waited for a limit: the server's latency bound the run";
  std::string waits;
  for (const auto& [limit, seconds] : wait_s)
    waits += fmt::format("{}{} {:.1f} s", waits.empty() ? "" : ", ", limit, seconds);
  return s +
         fmt::format("the limit that bound the run: {} (request-seconds waited: {})", bound, waits);
}

void VlmClient::add_billed(double usd) {
  std::lock_guard lock(impl_->mu);
  impl_->billed_usd += usd;
}

bool VlmClient::cost_capped() const {
  std::lock_guard lock(impl_->mu);
  return impl_->capped;
}

const EndpointOptions& VlmClient::options() const { return impl_->opt; }

std::string VlmClient::redact(std::string text) const { return impl_->redact(std::move(text)); }

void VlmClient::cancel() {
  impl_->cancel = true;
  impl_->cv.notify_all();
}

bool VlmClient::cancelled() const { return impl_->cancel; }

std::string VlmClient::request_hash(const ChatRequest& request) {
  std::vector<ImagePtr> imgs;
  for (const Message& m : request.messages)
    for (const ContentPart& p : m.content)
      if (p.is_image()) imgs.push_back(impl_->image(p.image));
  return sha256_hex(impl_->canonical(request, imgs, Impl::kKey).dump());
}

void VlmClient::set_batch_answers(
    std::shared_ptr<const std::map<std::string, BatchAnswer>> answers) {
  std::lock_guard lock(impl_->batch_mu);
  impl_->batch_answers = std::move(answers);
}

std::map<std::string, std::string> VlmClient::take_deferred() {
  std::lock_guard lock(impl_->batch_mu);
  return std::exchange(impl_->deferred, {});
}

std::string VlmClient::batch_endpoint() const { return dialect_of(impl_->opt).batch_endpoint; }

ApiResponse VlmClient::api_request(const std::string& path, const std::string& body,
                                   const std::string& content_type) {
  Impl& im = *impl_;
  ApiResponse out;
  const std::string url = dialect_of(im.opt).api_url(im.opt, im.base(), path);
  const std::string what = (content_type.empty() ? "GET " : "POST ") + path;
  for (int retry = 0; retry <= im.opt.max_retries; ++retry) {
    vlm_detail::HttpRequest req = im.http_request_to(url);
    HttpResponse r;
    if (content_type.empty()) {
      r = vlm_detail::http_get(req, im.cancel);
    } else {
      req.headers.push_back("Content-Type: " + content_type);
      req.headers.push_back("Expect:");
      req.body = body;
      r = vlm_detail::http_post(req, im.cancel);
    }
    out.http_status = static_cast<int>(r.status);
    bool retryable = false;
    if (r.cancelled) {
      out.error = "cancelled";
      break;
    } else if (!r.transport_ok) {
      out.error = what + ": network error: " + r.error;
      retryable = !r.tls_rejected;
    } else if (r.status == 200) {
      out.ok = true;
      out.body = std::move(r.body);
      return out;
    } else {
      out.error = what + ": HTTP " + std::to_string(r.status) + ": " + body_message(r.body);
      out.body = r.body;
      retryable = retryable_status(r.status);
    }
    out.error = im.redact(out.error);
    if (!retryable || retry == im.opt.max_retries) break;
    if (!im.sleep_for(im.backoff(retry, r.retry_after_s))) {
      out.error = "cancelled";
      break;
    }
  }
  return out;
}

EndpointCheck VlmClient::check_endpoint() {
  Impl& im = *impl_;
  const auto start = Clock::now();
  constexpr double kCheckLimitS = 15;
  const double limit = std::min(im.opt.timeout_s, kCheckLimitS);
  EndpointCheck check;
  auto done = [&]() -> EndpointCheck {
    check.error = im.redact(check.error);
    check.seconds = seconds_since(start);
    return std::move(check);
  };
  auto bounded = [&](vlm_detail::HttpRequest r) {
    r.timeout_s = limit;
    r.idle_timeout = false;
    r.connect_timeout_s = std::min(im.opt.connect_timeout_s, limit);
    return r;
  };

  if (dialect_of(im.opt).lists_models) {
    check.how = "GET /models";
    vlm_detail::HttpRequest get = bounded(im.http_request_to(im.base() + "/models"));
    HttpResponse r = vlm_detail::http_get(get, im.cancel);
    check.http_status = static_cast<int>(r.status);
    if (!r.transport_ok) {
      check.error = im.transport_problem(r, get.url, "GET /models");
      return done();
    }
    if (r.status == 401 || r.status == 403) {
      check.error = im.key_problem(r.status, r.body);
      return done();
    }
    if (r.status == 200) {
      json body = json::parse(r.body, nullptr, false);
      if (!body.is_discarded()) {
        check.ok = true;
        if (body.is_object() && body.contains("data") && body["data"].is_array())
          for (const json& m : body["data"])
            if (m.is_object() && m.contains("id") && m["id"].is_string())
              check.models.push_back(m["id"]);
        return done();
      }
      // A 200 that is not JSON (a web UI or a proxy page): ask for a completion instead.
    } else if (r.status != 404 && r.status != 405) {
      check.error = "GET /models: HTTP " + std::to_string(r.status) + ": " + body_message(r.body);
      return done();
    }
  }

  // One tiny completion, never cached: the endpoint works if it answers at all.
  check.how = "one-token completion";
  json body;
  if (dialect_of(im.opt).model_in_body) body["model"] = im.opt.model;
  body["temperature"] = im.opt.temperature;
  body[im.opt.max_tokens_field] = 1;
  body["top_p"] = im.opt.top_p;
  if (im.opt.seed) body["seed"] = *im.opt.seed;
  body["messages"] = json::array({{{"role", "user"}, {"content", "Reply with OK."}}});
  vlm_detail::HttpRequest post = bounded(im.http_request(body.dump()));
  std::erase(post.headers, std::string("Accept: text/event-stream"));  // not streamed
  HttpResponse r = vlm_detail::http_post(post, im.cancel);
  check.http_status = static_cast<int>(r.status);
  if (!r.transport_ok) {
    check.error = im.transport_problem(r, post.url, "the one-token completion");
    return done();
  }
  if (r.status == 401 || r.status == 403) {
    check.error = im.key_problem(r.status, r.body);
    return done();
  }
  Attempt a = classify(r, false, im.opt);
  check.ok = a.kind == Attempt::kOk;
  if (!check.ok) check.error = "one-token completion: " + a.error;
  if (check.ok && !a.served_model.empty()) check.models.push_back(a.served_model);
  return done();
}

ChatResult VlmClient::complete(const ChatRequest& request) {
  Impl& im = *impl_;
  const auto start = Clock::now();
  ChatResult result;
  // Every return goes through here: elapsed_s is set on every path.
  auto done = [&]() -> ChatResult {
    result.elapsed_s = seconds_since(start);
    return std::move(result);
  };
  std::vector<ImagePtr> imgs;
  for (const Message& m : request.messages)
    for (const ContentPart& p : m.content)
      if (p.is_image()) imgs.push_back(im.image(p.image));
  result.request_hash = sha256_hex(im.canonical(request, imgs, Impl::kKey).dump());

  auto price = [&] {
    if (auto p = price_for(im.opt, result.served_model)) {
      result.cost_known = true;
      if (result.batch && p->batch_input_per_mtok >= 0 && p->batch_output_per_mtok >= 0) {
        result.cost_usd =
            cost_of(Price{p->batch_input_per_mtok, p->batch_output_per_mtok}, result.usage);
        return;
      }
      if (result.batch && !im.batch_price_warned.exchange(true))
        rar::log::warn(
            "the price table has no batch prices for {} (batch_input_per_mtok, "
            "batch_output_per_mtok): batch answers are priced at list",
            im.opt.model);
      result.cost_usd = cost_of(*p, result.usage);
    }
  };
  // An answer received (and paid for): kept, priced, cached unless cut.
  auto accept = [&](Attempt& a, double latency_s) {
    result.ok = true;
    // A server may repeat the key in its answer: never kept, in the results or the cache.
    result.text = im.redact(std::move(a.text));
    result.finish_reason = std::move(a.finish_reason);
    result.usage = a.usage;
    result.served_model = std::move(a.served_model);
    result.system_fingerprint = std::move(a.system_fingerprint);
    result.latency_s = latency_s;
    price();
    // A cut answer is an answer, but not one to keep: asking again may do better.
    if (im.cache && im.cache_opt.mode != CacheMode::kOff && !result.truncated()) {
      json entry{{"text", result.text},
                 {"finish_reason", result.finish_reason},
                 {"prompt_tokens", result.usage.prompt_tokens},
                 {"completion_tokens", result.usage.completion_tokens},
                 {"cached_prompt_tokens", result.usage.cached_prompt_tokens},
                 {"reasoning_tokens", result.usage.reasoning_tokens},
                 {"served_model", result.served_model},
                 {"system_fingerprint", result.system_fingerprint}};
      try {
        im.cache->put(result.request_hash, im.opt.model, entry.dump());
      } catch (const std::exception& e) {
        if (!im.cache_write_warned.exchange(true))
          rar::log::warn(
              "{}; the answers are kept in the results, but not in the cache (this warning "
              "is shown once)",
              e.what());
        else
          rar::log::debug("{}", e.what());
      }
    }
  };

  std::optional<std::string> stored;
  if (im.cache && im.cache_opt.mode == CacheMode::kUse) {
    try {
      stored = im.cache->get(result.request_hash);
    } catch (const std::exception& e) {
      if (!im.cache_read_warned.exchange(true))
        rar::log::warn("{}; asking the model instead (warned once)", e.what());
    }
  }
  if (stored) {
    json a = json::parse(*stored, nullptr, false);
    auto str = [&](const char* key) {
      return a.contains(key) && a[key].is_string() ? a[key].get<std::string>() : std::string();
    };
    auto num = [&](const char* key) {
      return a.contains(key) && a[key].is_number_integer() ? a[key].get<long>() : 0L;
    };
    if (a.is_object() && a.contains("text") && a["text"].is_string()) {
      if (str("finish_reason") == "length") {
        // Written by a version that cached cut answers: ask again.
        rar::log::debug(
            "response cache entry {} is a cut answer (finish_reason length); asking "
            "the model again",
            result.request_hash.substr(0, 12));
      } else {
        result.ok = true;
        result.cached = true;
        result.text = a["text"];
        result.finish_reason = str("finish_reason");
        result.usage.prompt_tokens = num("prompt_tokens");
        result.usage.completion_tokens = num("completion_tokens");
        result.usage.cached_prompt_tokens = num("cached_prompt_tokens");
        result.usage.reasoning_tokens = num("reasoning_tokens");
        result.served_model = str("served_model");
        result.system_fingerprint = str("system_fingerprint");
        result.http_status = 200;
        price();
        return done();
      }
    } else {
      rar::log::warn("response cache entry {} is unreadable; asking the model again",
                     result.request_hash.substr(0, 12));
    }
  }

  std::shared_ptr<const std::map<std::string, BatchAnswer>> answers;
  {
    std::lock_guard lock(im.batch_mu);
    answers = im.batch_answers;
  }
  if (answers) {
    auto it = answers->find(result.request_hash);
    if (it == answers->end()) {  // for the next batch: nothing is sent now
      json wire = im.canonical(request, imgs, Impl::kInline);
      if (!dialect_of(im.opt).model_in_body) wire["model"] = deployment_of(im.opt);
      wire.erase("stream");  // a batch answer is never streamed
      wire.erase("stream_options");
      {
        std::lock_guard lock(im.batch_mu);
        im.deferred[result.request_hash] = wire.dump();
      }
      result.deferred = true;
      result.error = "deferred to a batch";
      return done();
    }
    // The batch's answer, read as the same HTTP answer sent directly would be.
    const BatchAnswer& b = it->second;
    result.batch = true;
    result.batch_id = b.batch_id;
    result.attempts = 1;
    result.http_status = b.status_code;
    if (b.status_code == 0) {
      result.error =
          im.redact(b.batch_id.empty() ? b.error : "batch " + b.batch_id + ": " + b.error);
      return done();
    }
    HttpResponse r;
    r.transport_ok = true;
    r.status = b.status_code;
    r.body = b.body;
    Attempt a = classify(r, false, im.opt);
    if (a.kind == Attempt::kOk) {
      accept(a, 0);
      return done();
    }
    result.error = im.redact("batch " + b.batch_id + ": " + a.error);
    return done();
  }

  // The body's text only: its images are read from their files as it is sent.
  const vlm_detail::HttpRequest post = im.wire_request(request, imgs);
  const long estimate = im.estimate_tokens(request);
  // The cap reserves this request's estimated cost while it is in flight: its prompt and a
  // quarter of --max-tokens (what the TPM limit assumes too).
  double reserve_usd = 0;
  if (im.opt.max_cost_usd > 0) {
    Usage expected;
    expected.prompt_tokens = im.estimate(request, imgs).prompt_tokens();
    expected.completion_tokens = im.opt.max_tokens / 4;
    if (auto p = price_for(im.opt, "")) reserve_usd = cost_of(*p, expected);
  }
  std::string last_error;
  for (int retry = 0; retry <= im.opt.max_retries; ++retry) {
    long id = 0;
    if (!im.acquire(estimate, &id)) {
      last_error = "cancelled";
      break;
    }
    if (const int verdict = im.reserve(reserve_usd); verdict == Impl::kCancelled) {
      im.release(id, 0);
      last_error = "cancelled";
      break;
    } else if (verdict == Impl::kCapped) {
      im.release(id, 0);
      result.cost_capped = true;
      result.error = fmt::format("not sent: the cost cap --max-cost {} is reached (billed ${:.4f})",
                                 im.opt.max_cost_usd, billed_usd());
      return done();
    }
    HttpResponse r = vlm_detail::http_post(post, im.cancel);
    Attempt a = classify(r, im.opt.stream, im.opt);
    im.release(id, a.kind == Attempt::kOk ? a.usage.prompt_tokens + a.usage.completion_tokens : 0);
    im.feedback(r, a.kind == Attempt::kOk);
    ++result.attempts;
    result.http_status = static_cast<int>(r.status);
    if (a.kind == Attempt::kOk) {
      accept(a, r.seconds);
      im.unreserve(reserve_usd, result.cost_usd);
      return done();
    }
    im.unreserve(reserve_usd, 0);
    last_error = im.redact(a.error);
    if (a.kind != Attempt::kRetryable) break;
    if (retry == im.opt.max_retries) {
      last_error += " (gave up after " + std::to_string(result.attempts) + " attempts)";
      break;
    }
    double delay = im.backoff(retry, r.retry_after_s);
    rar::log::debug("request {}: attempt {} failed ({}); retrying in {:.2f} s",
                    result.request_hash.substr(0, 12), result.attempts, last_error, delay);
    if (!im.sleep_for(delay)) {
      last_error = "cancelled";
      break;
    }
  }
  result.ok = false;
  result.error = last_error;
  return done();
}

}  // namespace rar
