#include <openssl/evp.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>
#include <unordered_map>

#include "cache.hpp"
#include "http.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using vlm_detail::HttpResponse;

struct EncodedImage {
  std::string mime;
  std::string bytes;
  std::string sha256;
};
using ImagePtr = std::shared_ptr<const EncodedImage>;

std::string base64(const std::string& bytes) {
  std::string out(4 * ((bytes.size() + 2) / 3), '\0');
  int n = EVP_EncodeBlock(reinterpret_cast<unsigned char*>(out.data()),
                          reinterpret_cast<const unsigned char*>(bytes.data()),
                          static_cast<int>(bytes.size()));
  out.resize(static_cast<std::size_t>(n));
  return out;
}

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

// What one HTTP attempt amounted to.
struct Attempt {
  enum Kind { kOk, kRetryable, kFatal, kCancelled } kind = kFatal;
  std::string error;
  std::string text, finish_reason, model;
  Usage usage;
};

Attempt classify(const HttpResponse& r) {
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
    a.error = "network error: " + r.error;
    return a;
  }
  json body = json::parse(r.body, nullptr, false);
  if (r.status != 200) {
    std::string message;
    if (!body.is_discarded() && body.is_object() && body.contains("error")) {
      const json& e = body["error"];
      message = e.is_object() && e.contains("message") && e["message"].is_string()
                    ? e["message"].get<std::string>()
                    : e.dump();
    } else {
      message = excerpt(r.body);
    }
    a.kind = (r.status == 429 || r.status == 408 || r.status >= 500) ? Attempt::kRetryable
                                                                     : Attempt::kFatal;
    a.error = "HTTP " + std::to_string(r.status) + ": " + excerpt(message);
    return a;
  }
  a.kind = Attempt::kRetryable;  // a 200 with a garbled body is a server glitch: try again
  if (body.is_discarded() || !body.is_object()) {
    a.error = "HTTP 200 with a body that is not a JSON object: " + excerpt(r.body);
    return a;
  }
  if (!body.contains("choices") || !body["choices"].is_array() || body["choices"].empty()) {
    a.error = "HTTP 200 with no choices: " + excerpt(r.body);
    return a;
  }
  const json& choice = body["choices"][0];
  if (!choice.is_object() || !choice.contains("message") || !choice["message"].is_object()) {
    a.error = "HTTP 200 with a choice that has no message: " + excerpt(r.body);
    return a;
  }
  const json& content = choice["message"].value("content", json());
  if (content.is_string()) {
    a.text = content.get<std::string>();
  } else if (content.is_array()) {  // some servers answer with content parts
    for (const json& part : content)
      if (part.is_object() && part.value("type", "") == "text") a.text += part.value("text", "");
  }
  if (choice.contains("finish_reason") && choice["finish_reason"].is_string())
    a.finish_reason = choice["finish_reason"].get<std::string>();
  if (body.contains("usage") && body["usage"].is_object()) {
    const json& u = body["usage"];
    if (u.contains("prompt_tokens") && u["prompt_tokens"].is_number())
      a.usage.prompt_tokens = u["prompt_tokens"].get<long>();
    if (u.contains("completion_tokens") && u["completion_tokens"].is_number())
      a.usage.completion_tokens = u["completion_tokens"].get<long>();
  }
  if (body.contains("model") && body["model"].is_string()) a.model = body["model"];
  a.kind = Attempt::kOk;
  return a;
}

}  // namespace

int ChatRequest::image_count() const {
  int n = 0;
  for (const Message& m : messages)
    for (const ContentPart& p : m.content) n += p.is_image() ? 1 : 0;
  return n;
}

struct VlmClient::Impl {
  EndpointOptions opt;
  CacheOptions cache_opt;
  std::unique_ptr<vlm_detail::ResponseCache> cache;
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
  std::mt19937_64 rng{std::random_device{}()};

  std::mutex images_mu;
  std::unordered_map<std::string, ImagePtr> images;  // by source key

  // Replaces every occurrence of the key, so that no error can carry it.
  std::string redact(std::string s) const {
    if (api_key.size() < 4) return s;
    for (std::size_t p; (p = s.find(api_key)) != std::string::npos;)
      s.replace(p, api_key.size(), "[redacted]");
    return s;
  }

  ImagePtr image(const std::filesystem::path& path);
  json canonical(const ChatRequest& req, const std::vector<ImagePtr>& imgs, bool wire) const;
  long estimate_tokens(const ChatRequest& req) const;
  bool acquire(long tokens, long* id);  // false when cancelled
  void release(long id, long actual_tokens);
  bool sleep_for(double seconds);  // false when cancelled
  double backoff(int retry, double retry_after);
  vlm_detail::HttpRequest http_request(const std::string& body) const;
};

ImagePtr VlmClient::Impl::image(const std::filesystem::path& path) {
  std::error_code ec;
  auto abs = std::filesystem::absolute(path, ec);
  auto size = std::filesystem::file_size(path, ec);
  if (ec) throw std::runtime_error("cannot read image " + path.string() + ": " + ec.message());
  auto mtime = std::filesystem::last_write_time(path, ec).time_since_epoch().count();
  const ImageOptions& io = opt.images;
  std::string key = abs.string() + "\n" + std::to_string(size) + "\n" + std::to_string(mtime) +
                    "\n" + io.format + "\n" + std::to_string(io.max_side) + "\n" +
                    std::to_string(io.quality);
  {
    std::lock_guard lock(images_mu);
    if (auto it = images.find(key); it != images.end()) return it->second;
  }
  // Re-encoding is the slow part of building a request, so encoded images are kept in the
  // work dir under the hash of (source file identity, encoding options).
  std::string ext = io.format == "png" ? ".png" : ".jpg";
  auto stored = image_dir / (sha256_hex(key) + ext);
  auto img = std::make_shared<EncodedImage>();
  img->mime = io.format == "png" ? "image/png" : "image/jpeg";
  if (std::filesystem::exists(stored, ec)) {
    img->bytes = read_file(stored);
  } else {
    img->bytes = encode_image(path, io).second;
    write_file_atomic(stored, img->bytes);
  }
  img->sha256 = sha256_hex(img->bytes);
  std::lock_guard lock(images_mu);
  return images.emplace(key, img).first->second;
}

// The request body. With wire == false images are named by the SHA-256 of their bytes
// instead of carrying them: that form is hashed for the cache key.
json VlmClient::Impl::canonical(const ChatRequest& req, const std::vector<ImagePtr>& imgs,
                                bool wire) const {
  json body;
  if (!(wire && opt.azure)) body["model"] = opt.model;
  body["temperature"] = opt.temperature;
  body["max_tokens"] = opt.max_tokens;
  body["top_p"] = opt.top_p;
  if (opt.seed) body["seed"] = *opt.seed;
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
        std::string url = wire ? "data:" + img.mime + ";base64," + base64(img.bytes)
                               : img.mime + ";sha256," + img.sha256;
        parts.push_back(
            {{"type", "image_url"}, {"image_url", {{"url", url}, {"detail", opt.images.detail}}}});
      }
      msg["content"] = std::move(parts);
    }
    messages.push_back(std::move(msg));
  }
  body["messages"] = std::move(messages);
  return body;
}

long VlmClient::Impl::estimate_tokens(const ChatRequest& req) const {
  long chars = 0;
  for (const Message& m : req.messages)
    for (const ContentPart& p : m.content) chars += static_cast<long>(p.text.size());
  // ~4 characters per token; a high-detail image costs up to ~765 tokens on OpenAI.
  return chars / 4 + 765L * req.image_count() + opt.max_tokens / 4;
}

bool VlmClient::Impl::acquire(long tokens, long* id) {
  std::unique_lock lock(mu);
  while (true) {
    if (cancel) return false;
    auto now = Clock::now();
    while (!window.empty() && now - window.front().at >= std::chrono::seconds(60))
      window.pop_front();
    long used = 0;
    for (const Sent& s : window) used += s.tokens;
    bool slot = in_flight < std::max(1, opt.concurrency);
    bool rpm_ok = opt.rpm <= 0 || static_cast<double>(window.size()) < opt.rpm;
    bool tpm_ok = opt.tpm <= 0 || window.empty() || static_cast<double>(used + tokens) <= opt.tpm;
    if (slot && rpm_ok && tpm_ok) {
      ++in_flight;
      *id = next_id++;
      if (opt.rpm > 0 || opt.tpm > 0) window.push_back({now, tokens, *id});
      return true;
    }
    if (slot && !window.empty())
      cv.wait_until(lock, window.front().at + std::chrono::seconds(60));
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

vlm_detail::HttpRequest VlmClient::Impl::http_request(const std::string& body) const {
  vlm_detail::HttpRequest r;
  std::string base = opt.base_url;
  while (!base.empty() && base.back() == '/') base.pop_back();
  if (opt.azure) {
    std::string deployment = opt.azure_deployment.empty() ? opt.model : opt.azure_deployment;
    r.url = base + "/openai/deployments/" + deployment +
            "/chat/completions?api-version=" + opt.azure_api_version;
    if (!api_key.empty()) r.headers.push_back("api-key: " + api_key);
  } else {
    r.url = base + "/chat/completions";
    if (!api_key.empty()) r.headers.push_back("Authorization: Bearer " + api_key);
  }
  r.headers.push_back("Content-Type: application/json");
  r.headers.push_back("Expect:");  // no 100-continue round trip for large bodies
  r.body = body;
  r.timeout_s = opt.timeout_s;
  r.connect_timeout_s = opt.connect_timeout_s;
  r.ca_bundle = opt.ca_bundle;
  r.verify_tls = !opt.insecure;
  return r;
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
  if (!endpoint.ca_bundle.empty() && !std::filesystem::is_regular_file(endpoint.ca_bundle))
    throw std::invalid_argument("--ca-bundle " + endpoint.ca_bundle + ": no such file");
  if (endpoint.insecure)
    spdlog::warn(
        "--insecure: TLS certificates and host names of {} are NOT verified; anyone on "
        "the path can read the API key and the answers",
        endpoint.base_url);
  if (!endpoint.api_key_env.empty()) {
    const char* key = std::getenv(endpoint.api_key_env.c_str());
    if (key && *key)
      impl_->api_key = key;
    else
      spdlog::warn("environment variable {} is not set: requests carry no API key",
                   endpoint.api_key_env);
  }
  impl_->opt = std::move(endpoint);
  impl_->cache_opt = cache;
  impl_->image_dir = work_dir / "vlm-images";
  if (cache.mode != CacheMode::kOff && !cache.path.empty())
    impl_->cache = std::make_unique<vlm_detail::ResponseCache>(cache.path);
}

VlmClient::~VlmClient() = default;

const EndpointOptions& VlmClient::options() const { return impl_->opt; }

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
  return sha256_hex(impl_->canonical(request, imgs, false).dump());
}

ChatResult VlmClient::complete(const ChatRequest& request) {
  Impl& im = *impl_;
  auto start = Clock::now();
  ChatResult result;
  std::vector<ImagePtr> imgs;
  for (const Message& m : request.messages)
    for (const ContentPart& p : m.content)
      if (p.is_image()) imgs.push_back(im.image(p.image));
  result.request_hash = sha256_hex(im.canonical(request, imgs, false).dump());

  auto price = [&](const Usage& u) {
    if (auto it = im.opt.prices.find(im.opt.model); it != im.opt.prices.end()) {
      result.cost_known = true;
      result.cost_usd = (u.prompt_tokens * it->second.input_per_mtok +
                         u.completion_tokens * it->second.output_per_mtok) /
                        1e6;
    }
  };

  if (im.cache && im.cache_opt.mode == CacheMode::kUse) {
    if (auto stored = im.cache->get(result.request_hash)) {
      json a = json::parse(*stored, nullptr, false);
      if (a.is_object() && a.contains("text") && a["text"].is_string()) {
        result.ok = true;
        result.cached = true;
        result.text = a["text"];
        result.finish_reason = a.value("finish_reason", "");
        result.usage.prompt_tokens = a.value("prompt_tokens", 0L);
        result.usage.completion_tokens = a.value("completion_tokens", 0L);
        result.http_status = 200;
        price(result.usage);
        result.elapsed_s = seconds_since(start);
        return result;
      }
      spdlog::warn("response cache entry {} is unreadable; asking the model again",
                   result.request_hash.substr(0, 12));
    }
  }

  const std::string body = im.canonical(request, imgs, true).dump();
  const long estimate = im.estimate_tokens(request);
  std::string last_error;
  for (int retry = 0; retry <= im.opt.max_retries; ++retry) {
    long id = 0;
    if (!im.acquire(estimate, &id)) {
      last_error = "cancelled";
      break;
    }
    HttpResponse r = vlm_detail::http_post(im.http_request(body), im.cancel);
    Attempt a = classify(r);
    im.release(id, a.kind == Attempt::kOk ? a.usage.prompt_tokens + a.usage.completion_tokens : 0);
    ++result.attempts;
    result.http_status = static_cast<int>(r.status);
    if (a.kind == Attempt::kOk) {
      result.ok = true;
      result.text = std::move(a.text);
      result.finish_reason = std::move(a.finish_reason);
      result.usage = a.usage;
      result.latency_s = r.seconds;
      price(result.usage);
      if (im.cache && im.cache_opt.mode != CacheMode::kOff) {
        json stored{{"text", result.text},
                    {"finish_reason", result.finish_reason},
                    {"prompt_tokens", result.usage.prompt_tokens},
                    {"completion_tokens", result.usage.completion_tokens}};
        im.cache->put(result.request_hash, im.opt.model, stored.dump());
      }
      result.elapsed_s = seconds_since(start);
      return result;
    }
    last_error = im.redact(a.error);
    if (a.kind != Attempt::kRetryable) break;
    if (retry == im.opt.max_retries) {
      last_error += " (gave up after " + std::to_string(result.attempts) + " attempts)";
      break;
    }
    double delay = im.backoff(retry, r.retry_after_s);
    spdlog::debug("request {}: attempt {} failed ({}); retrying in {:.2f} s",
                  result.request_hash.substr(0, 12), result.attempts, last_error, delay);
    if (!im.sleep_for(delay)) {
      last_error = "cancelled";
      break;
    }
  }
  result.ok = false;
  result.error = last_error;
  result.elapsed_s = seconds_since(start);
  return result;
}

}  // namespace rar
