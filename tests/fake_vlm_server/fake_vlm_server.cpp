#include "fake_vlm_server.hpp"

#define CPPHTTPLIB_OPENSSL_SUPPORT
#include <httplib.h>
#include <openssl/evp.h>

#include <chrono>
#include <cmath>
#include <set>
#include <sstream>
#include <stdexcept>

#include "rar/image.hpp"

namespace rar::test {
namespace {

using json = nlohmann::json;

bool base64_decode(const std::string& in, std::string* out) {
  if (in.size() % 4 != 0) return false;
  out->assign(3 * in.size() / 4, '\0');
  int n = EVP_DecodeBlock(reinterpret_cast<unsigned char*>(out->data()),
                          reinterpret_cast<const unsigned char*>(in.data()),
                          static_cast<int>(in.size()));
  if (n < 0) return false;
  std::size_t pad = 0;
  if (!in.empty() && in.back() == '=') ++pad;
  if (in.size() > 1 && in[in.size() - 2] == '=') ++pad;
  out->resize(static_cast<std::size_t>(n) - pad);
  return true;
}

// Checks one image_url part; returns the problem or "".
std::string check_image(json& part) {
  if (!part.contains("image_url") || !part["image_url"].is_object() ||
      !part["image_url"].contains("url") || !part["image_url"]["url"].is_string())
    return "image_url part without image_url.url";
  std::string url = part["image_url"]["url"];
  std::size_t comma = url.find(',');
  std::string prefix = url.substr(0, comma);
  if (comma == std::string::npos ||
      (prefix != "data:image/jpeg;base64" && prefix != "data:image/png;base64"))
    return "image url is not a base64 JPEG/PNG data URL";
  std::string bytes;
  if (!base64_decode(url.substr(comma + 1), &bytes)) return "image data is not valid base64";
  try {
    rar::decode_image(bytes, "image_url data");
  } catch (const std::runtime_error&) {
    return "image data does not decode";
  }
  part["image_url"]["url"] = prefix + ",<" + std::to_string(bytes.size()) + " bytes>";
  if (part["image_url"].contains("detail")) {
    const json& d = part["image_url"]["detail"];
    if (!d.is_string() || (d != "low" && d != "high" && d != "auto"))
      return "image detail must be low, high or auto";
  }
  return "";
}

bool near(const json& v, double want) {
  return v.is_number() && std::fabs(v.get<double>() - want) < 1e-9;
}

// What a reply says about itself besides the text.
struct Meta {
  std::optional<std::string> model;  // nullopt: no "model" field
  std::string fingerprint;
  long cached_tokens = -1;
  long reasoning_tokens = -1;
};

long completion_tokens(const std::string& text) { return static_cast<long>(text.size() / 4 + 1); }

json usage_json(long prompt_tokens, long completion, const Meta& meta) {
  if (meta.reasoning_tokens >= 0) completion += meta.reasoning_tokens;
  json u{{"prompt_tokens", prompt_tokens},
         {"completion_tokens", completion},
         {"total_tokens", prompt_tokens + completion}};
  if (meta.cached_tokens >= 0) u["prompt_tokens_details"] = {{"cached_tokens", meta.cached_tokens}};
  if (meta.reasoning_tokens >= 0)
    u["completion_tokens_details"] = {{"reasoning_tokens", meta.reasoning_tokens}};
  return u;
}

void add_identity(json& body, const Meta& meta) {
  if (meta.model) body["model"] = *meta.model;
  if (!meta.fingerprint.empty()) body["system_fingerprint"] = meta.fingerprint;
}

json completion(const std::string& text, const std::string& finish, long prompt_tokens,
                const Meta& meta) {
  json body{{"id", "chatcmpl-fake"},
            {"object", "chat.completion"},
            {"choices",
             {{{"index", 0},
               {"message", {{"role", "assistant"}, {"content", text}}},
               {"finish_reason", finish}}}},
            {"usage", usage_json(prompt_tokens, completion_tokens(text), meta)}};
  add_identity(body, meta);
  return body;
}

// The completion as sent. Text that is not UTF-8 goes out raw inside the JSON string, the
// way a server with a broken encoder sends it (nlohmann would refuse to write it).
std::string completion_body(const std::string& text, const std::string& finish, long prompt_tokens,
                            const Meta& meta) {
  try {
    return completion(text, finish, prompt_tokens, meta).dump();
  } catch (const json::type_error&) {
    const std::string marker = "\x01raw-content\x01";
    std::string body = completion(marker, finish, prompt_tokens, meta).dump();
    std::string escaped;
    for (char c : text) {
      if (c == '"' || c == '\\') escaped += '\\';
      if (static_cast<unsigned char>(c) < 0x20) continue;
      escaped += c;
    }
    const std::string quoted_marker = json(marker).dump();
    body.replace(body.find(quoted_marker), quoted_marker.size(), '"' + escaped + '"');
    return body;
  }
}

std::string sse(const json& chunk) {
  return "data: " + chunk.dump(-1, ' ', false, json::error_handler_t::replace) + "\n\n";
}

json chunk_json(json choices, const Meta& meta) {
  json c{{"id", "chatcmpl-fake"},
         {"object", "chat.completion.chunk"},
         {"created", 1700000000},
         {"choices", std::move(choices)}};
  add_identity(c, meta);
  return c;
}

// The events of a streamed answer, OpenAI style: the text in pieces of about 8 bytes (cut
// on UTF-8 character boundaries), the finish_reason, the usage when asked for, [DONE].
std::vector<std::string> stream_events(const std::string& text, const std::string& finish,
                                       long prompt_tokens, const Meta& meta, bool include_usage) {
  std::vector<std::string> events;
  events.push_back(": fake-vlm stream\n\nevent: chunk\n" +
                   sse(chunk_json({{{"index", 0},
                                    {"delta", {{"role", "assistant"}, {"content", ""}}},
                                    {"finish_reason", nullptr}}},
                                  meta)));
  for (std::size_t i = 0; i < text.size();) {
    std::size_t n = std::min<std::size_t>(8, text.size() - i);
    while (i + n < text.size() && (static_cast<unsigned char>(text[i + n]) & 0xC0) == 0x80) ++n;
    events.push_back(sse(chunk_json(
        {{{"index", 0}, {"delta", {{"content", text.substr(i, n)}}}, {"finish_reason", nullptr}}},
        meta)));
    i += n;
  }
  events.push_back(sse(
      chunk_json({{{"index", 0}, {"delta", json::object()}, {"finish_reason", finish}}}, meta)));
  if (include_usage) {
    json last = chunk_json(json::array(), meta);
    last["usage"] = usage_json(prompt_tokens, completion_tokens(text), meta);
    events.push_back(sse(last));
  }
  events.push_back("data: [DONE]\n\n");
  return events;
}

}  // namespace

std::string FakeVlmServer::default_answer(const std::string& user_text, std::optional<long> seed) {
  // The oracle sends the truth as a document: echo it.
  std::size_t doc = user_text.find("{\"connections\"");
  if (doc != std::string::npos) {
    int depth = 0;
    for (std::size_t i = doc; i < user_text.size(); ++i) {
      if (user_text[i] == '{') ++depth;
      if (user_text[i] == '}' && --depth == 0) {
        json parsed = json::parse(user_text.substr(doc, i - doc + 1), nullptr, false);
        if (!parsed.is_discarded()) return parsed.dump();
        break;
      }
    }
  }
  int max_part = -1;
  for (std::size_t p = user_text.find("part_"); p != std::string::npos;
       p = user_text.find("part_", p + 1)) {
    std::size_t i = p + 5;
    int v = 0;
    bool digits = false;
    while (i < user_text.size() && std::isdigit(static_cast<unsigned char>(user_text[i]))) {
      v = v * 10 + (user_text[i++] - '0');
      digits = true;
    }
    if (digits) max_part = std::max(max_part, v);
  }
  json conns = json::array();
  int n = max_part + 1;
  for (int i = 0; i + 1 < n; ++i) conns.push_back({{"part1", i}, {"part2", i + 1}});
  if (n > 2) {
    std::uint64_t h = 1469598103934665603ULL;  // FNV-1a
    for (unsigned char c : user_text) h = (h ^ c) * 1099511628211ULL;
    // A seeded request samples: another seed, (usually) another extra pair.
    if (seed)
      for (unsigned char c : std::to_string(*seed)) h = (h ^ c) * 1099511628211ULL;
    int a = static_cast<int>(h % n), b = static_cast<int>((h / n) % n);
    if (a != b && std::abs(a - b) != 1) conns.push_back({{"part1", a}, {"part2", b}});
  }
  return json{{"connections", conns}}.dump();
}

FakeVlmServer::FakeVlmServer(FakeExpectations expect, bool keep_alive, const FakeTls& tls,
                             int threads)
    : expect_(std::move(expect)) {
  tls_ = !tls.cert_file.empty();
  if (tls_) {
    auto ssl = std::make_unique<httplib::SSLServer>(tls.cert_file.c_str(), tls.key_file.c_str());
    if (!ssl->is_valid()) throw std::runtime_error("fake VLM server: bad TLS certificate or key");
    server_ = std::move(ssl);
  } else {
    server_ = std::make_unique<httplib::Server>();
  }
  if (keep_alive)
    server_->set_keep_alive_timeout(1);
  else
    server_->set_keep_alive_max_count(1);
  // Real servers (uvicorn, llama-server) send small answers with Nagle off; without it the
  // answer's header and body segments wait on the client's delayed ACK, ~40 ms a request.
  server_->set_tcp_nodelay(true);
  server_->new_task_queue = [threads] {
    return new httplib::ThreadPool(static_cast<size_t>(std::max(1, threads)));
  };
  server_->set_payload_max_length(512u << 20);
  auto handler = [this](const httplib::Request& req, httplib::Response& res) {
    std::string auth = req.has_header("Authorization") ? req.get_header_value("Authorization")
                                                       : req.get_header_value("api-key");
    handle(req.path, auth, req.body, &res);
  };
  server_->Post("/v1/chat/completions", handler);
  server_->Get("/v1/models", [this](const httplib::Request& req, httplib::Response& res) {
    FakeExpectations expect;
    {
      std::lock_guard lock(mu_);
      ++models_requests_;
      expect = expect_;
    }
    if (!expect.models_endpoint) {
      res.status = 404;
      res.set_content("404 page not found", "text/plain");
      return;
    }
    if (expect.models_status != 0) {
      res.status = expect.models_status;
      res.set_content(expect.models_body,
                      expect.models_body.rfind('{', 0) == 0 ? "application/json" : "text/html");
      return;
    }
    std::string auth = req.get_header_value("Authorization");
    if (expect.api_key && auth != "Bearer " + *expect.api_key) {
      res.status = 401;
      res.set_content(json{{"error",
                            {{"message", "Incorrect API key provided"},
                             {"type", "invalid_request_error"},
                             {"code", "invalid_api_key"}}}}
                          .dump(),
                      "application/json");
      return;
    }
    res.set_content(
        json{{"object", "list"},
             {"data", {{{"id", expect.model}, {"object", "model"}, {"owned_by", "fake"}}}}}
            .dump(),
        "application/json");
  });
  server_->Post(R"(/openai/deployments/([^/]+)/chat/completions)", handler);
  register_batch_api();
  port_ = server_->bind_to_any_port("127.0.0.1");
  if (port_ <= 0) throw std::runtime_error("fake VLM server: cannot bind 127.0.0.1");
  thread_ = std::thread([this] { server_->listen_after_bind(); });
  while (!server_->is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

FakeVlmServer::~FakeVlmServer() {
  {
    std::lock_guard lock(mu_);
    stopping_ = true;
  }
  stop_cv_.notify_all();
  hold_cv_.notify_all();
  server_->stop();
  if (thread_.joinable()) thread_.join();
}

std::string FakeVlmServer::base_url() const { return root_url() + "/v1"; }
std::string FakeVlmServer::root_url() const {
  return (tls_ ? "https://127.0.0.1:" : "http://127.0.0.1:") + std::to_string(port_);
}

void FakeVlmServer::script(std::vector<FakeReply> replies) {
  std::lock_guard lock(mu_);
  for (auto& r : replies) script_.push_back(std::move(r));
}

void FakeVlmServer::set_random_faults(double rate, std::vector<FakeReply::Kind> kinds,
                                      unsigned seed, double slow_s) {
  std::lock_guard lock(mu_);
  fault_rate_ = kinds.empty() ? 0 : rate;
  fault_kinds_ = std::move(kinds);
  fault_rng_.seed(seed);
  slow_s_ = slow_s;
}

std::map<std::string, int> FakeVlmServer::fault_counts() const {
  std::lock_guard lock(mu_);
  return fault_counts_;
}

std::string FakeVlmServer::kind_name(FakeReply::Kind kind) {
  switch (kind) {
    case FakeReply::kAnswer:
      return "answer";
    case FakeReply::kStatus429:
      return "429";
    case FakeReply::kStatus500:
      return "500";
    case FakeReply::kDrop:
      return "drop";
    case FakeReply::kSlow:
      return "slow";
    case FakeReply::kTruncated:
      return "truncated";
    case FakeReply::kHtml:
      return "html";
    case FakeReply::kEmptyChoices:
      return "empty-choices";
    case FakeReply::kLength:
      return "length";
    case FakeReply::kStatus400:
      return "400";
    case FakeReply::kStreamError:
      return "stream-error";
    case FakeReply::kReasoningLength:
      return "reasoning-length";
  }
  return "?";
}

void FakeVlmServer::set_rate_limit(FakeRateLimit limit) {
  std::lock_guard lock(mu_);
  rate_ = limit;
  window_start_ = -1;
  window_used_requests_ = 0;
  window_used_tokens_ = 0;
}

int FakeVlmServer::status_429_count() const {
  std::lock_guard lock(mu_);
  return rate_429_;
}

void FakeVlmServer::set_delay(double seconds) {
  std::lock_guard lock(mu_);
  delay_s_ = seconds;
}

void FakeVlmServer::set_expectations(FakeExpectations expect) {
  std::lock_guard lock(mu_);
  expect_ = std::move(expect);
}

std::vector<SeenRequest> FakeVlmServer::requests() const {
  std::lock_guard lock(mu_);
  return seen_;
}

int FakeVlmServer::request_count() const {
  std::lock_guard lock(mu_);
  return static_cast<int>(seen_.size());
}

int FakeVlmServer::models_request_count() const {
  std::lock_guard lock(mu_);
  return models_requests_;
}

int FakeVlmServer::max_in_flight() const {
  std::lock_guard lock(mu_);
  return max_in_flight_;
}

int FakeVlmServer::invalid_count() const {
  std::lock_guard lock(mu_);
  int n = 0;
  for (const auto& s : seen_) n += s.valid ? 0 : 1;
  return n;
}

bool FakeVlmServer::wait(double seconds) {
  std::unique_lock lock(mu_);
  return !stop_cv_.wait_for(lock, std::chrono::duration<double>(seconds),
                            [this] { return stopping_; });
}

void FakeVlmServer::handle(const std::string& path, const std::string& auth,
                           const std::string& body_text, void* response) {
  auto& res = *static_cast<httplib::Response*>(response);
  struct InFlight {
    FakeVlmServer* s;
    explicit InFlight(FakeVlmServer* server) : s(server) {
      std::lock_guard lock(s->mu_);
      s->max_in_flight_ = std::max(s->max_in_flight_, ++s->in_flight_);
    }
    ~InFlight() {
      std::lock_guard lock(s->mu_);
      --s->in_flight_;
    }
  } in_flight(this);
  FakeExpectations expect;
  {
    std::lock_guard lock(mu_);
    expect = expect_;
  }
  SeenRequest seen;
  seen.path = path;
  seen.authorization = auth;
  std::string problem;
  json body = json::parse(body_text, nullptr, false);
  bool azure_path = path.rfind("/openai/deployments/", 0) == 0;
  if (azure_path != expect.azure) problem = "unexpected path " + path;
  if (body.is_discarded() || !body.is_object()) {
    problem = "request body is not a JSON object";
  } else {
    if (!expect.azure && body.value("model", "") != expect.model)
      problem = "model is '" + body.value("model", "") + "', expected '" + expect.model + "'";
    if (!near(body.value("temperature", json()), expect.temperature))
      problem = "temperature is not " + std::to_string(expect.temperature);
    if (!near(body.value("top_p", json()), expect.top_p))
      problem = "top_p is not " + std::to_string(expect.top_p);
    // The limit under either name (--max-tokens-field).
    const json limit = body.contains("max_completion_tokens") ? body["max_completion_tokens"]
                                                              : body.value("max_tokens", json());
    if (!near(limit, expect.max_tokens) && !near(limit, 1))  // a one-token probe
      problem = "max_tokens is not " + std::to_string(expect.max_tokens);
    if (body.contains("reasoning_effort")) {
      const json& e = body["reasoning_effort"];
      if (!e.is_string() || (e != "low" && e != "medium" && e != "high"))
        problem = "reasoning_effort must be low, medium or high";
    }
    json& messages = body["messages"];
    if (!messages.is_array() || messages.empty()) {
      problem = "no messages";
    } else {
      for (json& m : messages) {
        std::string role = m.value("role", "");
        if (role != "system" && role != "user") problem = "message role '" + role + "'";
        json& content = m["content"];
        if (content.is_string()) {
          if (role == "user") seen.user_text += content.get<std::string>();
          continue;
        }
        if (!content.is_array()) {
          problem = "message content is neither a string nor a list of parts";
          continue;
        }
        for (json& part : content) {
          std::string type = part.value("type", "");
          if (type == "text") {
            if (role == "user") seen.user_text += part.value("text", "") + "\n";
          } else if (type == "image_url") {
            ++seen.images;
            if (std::string p = check_image(part); !p.empty()) problem = p;
          } else {
            problem = "content part of type '" + type + "'";
          }
        }
      }
    }
  }
  if (problem.empty() && expect.images && seen.images != *expect.images)
    problem = "request has " + std::to_string(seen.images) + " images, expected " +
              std::to_string(*expect.images);
  bool unauthorized = false;
  if (problem.empty() && expect.api_key) {
    std::string want = expect.azure ? *expect.api_key : "Bearer " + *expect.api_key;
    unauthorized = auth != want;
    if (unauthorized) problem = "missing or wrong credentials";
  }
  seen.valid = problem.empty();
  seen.problem = problem;
  if (!body.is_discarded()) seen.body = body;

  FakeReply reply;
  double delay = 0;
  bool rate_limited = false;
  std::vector<std::pair<std::string, std::string>> rate_headers;
  {
    std::lock_guard lock(mu_);
    seen_.push_back(seen);
    // The rate limits (FakeRateLimit): concurrency, then the window's budget.
    if (problem.empty() && rate_.max_in_flight > 0 && in_flight_ > rate_.max_in_flight)
      rate_limited = true;
    if (problem.empty() && (rate_.window_requests > 0 || rate_.window_tokens > 0)) {
      const double now =
          std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
              .count();
      if (window_start_ < 0 || now - window_start_ >= rate_.window_s) {
        window_start_ = window_start_ < 0
                            ? now
                            : window_start_ + rate_.window_s * std::floor((now - window_start_) /
                                                                          rate_.window_s);
        window_used_requests_ = 0;
        window_used_tokens_ = 0;
      }
      const json limit_field = body.contains("max_completion_tokens")
                                   ? body["max_completion_tokens"]
                                   : body.value("max_tokens", json(0));
      const long tokens = static_cast<long>(seen.user_text.size() / 4) + 85L * seen.images +
                          (limit_field.is_number_integer() ? limit_field.get<long>() : 0);
      const bool over_requests =
          rate_.window_requests > 0 && window_used_requests_ + 1 > rate_.window_requests;
      const bool over_tokens =
          rate_.window_tokens > 0 && window_used_tokens_ + tokens > rate_.window_tokens;
      if (over_requests || over_tokens) {
        rate_limited = true;
      } else if (!rate_limited) {
        ++window_used_requests_;
        window_used_tokens_ += tokens;
      }
      const std::string reset =
          std::to_string(std::max(0.0, window_start_ + rate_.window_s - now)) + "s";
      if (rate_.window_requests > 0) {
        rate_headers.emplace_back("x-ratelimit-limit-requests",
                                  std::to_string(rate_.window_requests));
        rate_headers.emplace_back("x-ratelimit-remaining-requests",
                                  std::to_string(rate_.window_requests - window_used_requests_));
        rate_headers.emplace_back("x-ratelimit-reset-requests", reset);
      }
      if (rate_.window_tokens > 0) {
        rate_headers.emplace_back("x-ratelimit-limit-tokens", std::to_string(rate_.window_tokens));
        rate_headers.emplace_back("x-ratelimit-remaining-tokens",
                                  std::to_string(rate_.window_tokens - window_used_tokens_));
        rate_headers.emplace_back("x-ratelimit-reset-tokens", reset);
      }
    }
    if (rate_limited) ++rate_429_;
    if (rate_limited) {
      // answered 429 below; the script and the faults wait for the next request
    } else if (problem.empty() && !script_.empty()) {
      reply = script_.front();
      script_.pop_front();
    } else if (problem.empty() && fault_rate_ > 0 &&
               std::uniform_real_distribution<double>(0, 1)(fault_rng_) < fault_rate_) {
      reply.kind = fault_kinds_[std::uniform_int_distribution<std::size_t>(
          0, fault_kinds_.size() - 1)(fault_rng_)];
      reply.delay_s = slow_s_;
      reply.retry_after_s = 1;
      ++fault_counts_[kind_name(reply.kind)];
    }
    delay = delay_s_;
  }
  for (const auto& [name, value] : rate_headers) res.set_header(name, value);
  if (rate_limited) {  // at once, as a hosted API refuses
    res.status = 429;
    if (rate_.retry_after) {
      std::ostringstream ra;
      ra << rate_.retry_after_s;
      res.set_header("Retry-After", ra.str());
    }
    res.set_content(
        R"({"error": {"message": "Rate limit reached for requests", "type": "requests", "code": "rate_limit_exceeded"}})",
        "application/json");
    return;
  }
  if (!problem.empty()) {
    res.status = unauthorized ? 401 : 400;
    res.set_content(
        json{{"error", {{"message", problem}, {"type", "invalid_request_error"}}}}.dump(),
        "application/json");
    return;
  }
  if (reply.kind == FakeReply::kSlow) delay += reply.delay_s;
  if (delay > 0 && !wait(delay)) return;

  long prompt_tokens = static_cast<long>(seen.user_text.size() / 4) + 85L * seen.images;
  std::optional<long> seed;
  if (!body.is_discarded() && body.contains("seed") && body["seed"].is_number_integer())
    seed = body["seed"].get<long>();
  std::string text = reply.text.empty() ? default_answer(seen.user_text, seed) : reply.text;
  if (reply.echo_key) {
    std::string key = auth.rfind("Bearer ", 0) == 0 ? auth.substr(7) : auth;
    const std::string masked =
        key.size() >= 10 ? key.substr(0, 6) + "..." + key.substr(key.size() - 4) : key;
    auto put = [&text](const std::string& what, const std::string& by) {
      for (std::size_t p = 0; (p = text.find(what, p)) != std::string::npos; p += by.size())
        text.replace(p, what.size(), by);
    };
    put("{key}", key);
    put("{masked}", masked);
  }
  Meta meta;
  meta.model = reply.served_model ? *reply.served_model : expect.model;
  if (meta.model->empty()) meta.model.reset();
  meta.fingerprint = reply.system_fingerprint;
  meta.cached_tokens = reply.cached_tokens;
  meta.reasoning_tokens = reply.reasoning_tokens;
  const bool stream = body.is_object() && body.value("stream", json(false)) == json(true);
  const bool include_usage =
      stream && body.contains("stream_options") && body["stream_options"].is_object() &&
      body["stream_options"].value("include_usage", json(false)) == json(true);

  // A streamed answer: the events, with the reply's pauses, then the end of the body.
  auto send_stream = [&](std::vector<std::string> events) {
    res.set_chunked_content_provider("text/event-stream", [this, events = std::move(events), reply](
                                                              size_t, httplib::DataSink& sink) {
      for (std::size_t i = 0; i < events.size(); ++i) {
        if (i > 0 && reply.chunk_interval_s > 0 && !wait(reply.chunk_interval_s)) return false;
        if (reply.stall_after_chunks >= 0 && static_cast<int>(i) == reply.stall_after_chunks &&
            !wait(reply.stall_s))
          return false;
        if (!sink.write(events[i].data(), events[i].size())) return false;
      }
      sink.done();
      return true;
    });
  };

  switch (reply.kind) {
    case FakeReply::kAnswer:
    case FakeReply::kSlow:
      if (stream) {
        send_stream(stream_events(text, "stop", prompt_tokens, meta, include_usage));
        return;
      }
      res.set_content(completion_body(text, "stop", prompt_tokens, meta), "application/json");
      return;
    case FakeReply::kLength: {
      std::string cut = text.substr(0, text.size() / 2);
      if (stream) {
        send_stream(stream_events(cut, "length", prompt_tokens, meta, include_usage));
        return;
      }
      res.set_content(completion(cut, "length", prompt_tokens, meta).dump(), "application/json");
      return;
    }
    case FakeReply::kReasoningLength: {
      const json limit = body.contains("max_completion_tokens") ? body["max_completion_tokens"]
                                                                : body.value("max_tokens", json(0));
      // Every token of the budget spent thinking: completion_tokens = reasoning_tokens.
      meta.reasoning_tokens = limit.is_number_integer() ? limit.get<long>() : 0;
      json answer = completion("", "length", prompt_tokens, meta);
      answer["usage"]["completion_tokens"] = meta.reasoning_tokens;
      answer["usage"]["total_tokens"] = prompt_tokens + meta.reasoning_tokens;
      if (stream) {
        std::vector<std::string> events = stream_events("", "length", prompt_tokens, meta, false);
        if (include_usage) {
          json last = chunk_json(json::array(), meta);
          last["usage"] = answer["usage"];
          events.insert(events.end() - 1, sse(last));
        }
        send_stream(std::move(events));
        return;
      }
      res.set_content(answer.dump(), "application/json");
      return;
    }
    case FakeReply::kStatus429:
      res.status = 429;
      res.set_header("Retry-After", std::to_string(static_cast<int>(reply.retry_after_s)));
      res.set_content(R"({"error": {"message": "Rate limit reached", "type": "rate_limit"}})",
                      "application/json");
      return;
    case FakeReply::kStreamError:
      if (stream) {
        std::vector<std::string> events = stream_events(text, "stop", prompt_tokens, meta, false);
        events.resize(2);
        events.push_back(sse({{"error",
                               {{"code", 500},
                                {"message", "The server had an error while streaming"},
                                {"type", "server_error"}}}}));
        send_stream(std::move(events));
        return;
      }
      [[fallthrough]];
    case FakeReply::kStatus500:
      res.status = 500;
      if (!reply.text.empty())
        res.set_content(reply.text, "text/plain");
      else
        res.set_content(R"({"error": {"message": "The server had an error", "type": "server"}})",
                        "application/json");
      return;
    case FakeReply::kStatus400:
      res.status = 400;
      if (reply.echo_key)
        res.set_content(json{{"error", {{"message", text}, {"type", "invalid_request"}}}}.dump(),
                        "application/json");
      else if (!reply.text.empty())
        res.set_content(reply.text, "text/plain");
      else
        res.set_content(R"({"error": {"message": "Invalid image", "type": "invalid_request"}})",
                        "application/json");
      return;
    case FakeReply::kDrop:
      res.set_content_provider(1000, "application/json",
                               [](size_t, size_t, httplib::DataSink&) { return false; });
      return;
    case FakeReply::kTruncated: {
      if (stream) {  // half the events, then a clean end without the last chunks
        std::vector<std::string> events =
            stream_events(text, "stop", prompt_tokens, meta, include_usage);
        events.resize(events.size() / 2);
        send_stream(std::move(events));
        return;
      }
      std::string full = completion(text, "stop", prompt_tokens, meta).dump();
      res.set_content(full.substr(0, full.size() / 2), "application/json");
      return;
    }
    case FakeReply::kHtml:
      res.set_content("<html><head><title>502 Bad Gateway</title></head><body>nginx</body></html>",
                      "text/html");
      return;
    case FakeReply::kEmptyChoices:
      if (stream) {
        send_stream({sse(chunk_json(json::array(), meta)), "data: [DONE]\n\n"});
        return;
      }
      res.set_content(R"({"id": "x", "object": "chat.completion", "choices": []})",
                      "application/json");
      return;
  }
}

}  // namespace rar::test

// ---------------------------------------------------------------------------------------
// The Batch API.

namespace rar::test {
namespace {

long now_s() {
  return static_cast<long>(std::chrono::duration_cast<std::chrono::seconds>(
                               std::chrono::system_clock::now().time_since_epoch())
                               .count());
}

void json_error(httplib::Response& res, int status, const std::string& message,
                const std::string& code = "invalid_request_error") {
  res.status = status;
  res.set_content(
      json{{"error", {{"message", message}, {"type", "invalid_request_error"}, {"code", code}}}}
          .dump(),
      "application/json");
}

}  // namespace

void FakeVlmServer::set_batch_faults(FakeBatchFaults faults) {
  std::lock_guard lock(mu_);
  batch_faults_ = std::move(faults);
}

void FakeVlmServer::hold_next_post(const std::string& path, HoldMode mode) {
  std::lock_guard lock(mu_);
  hold_path_ = path;
  hold_mode_ = mode;
  hold_released_ = false;
}

int FakeVlmServer::held_count() const {
  std::lock_guard lock(mu_);
  return held_;
}

void FakeVlmServer::release_hold() {
  {
    std::lock_guard lock(mu_);
    hold_released_ = true;
  }
  hold_cv_.notify_all();
}

bool FakeVlmServer::hold(const std::string& path, HoldMode mode) {
  std::unique_lock lock(mu_);
  if (hold_path_.empty() || path != hold_path_ || mode != hold_mode_) return false;
  hold_path_.clear();
  ++held_;
  hold_cv_.wait(lock, [this] { return hold_released_ || stopping_; });
  return true;
}

std::map<std::string, int> FakeVlmServer::batch_submissions() const {
  std::lock_guard lock(mu_);
  return submissions_;
}
int FakeVlmServer::batches_created() const {
  std::lock_guard lock(mu_);
  return static_cast<int>(batches_.size());
}
int FakeVlmServer::batch_polls() const {
  std::lock_guard lock(mu_);
  return batch_polls_;
}
int FakeVlmServer::uploads() const {
  std::lock_guard lock(mu_);
  return uploads_;
}
std::vector<json> FakeVlmServer::batch_create_bodies() const {
  std::lock_guard lock(mu_);
  return create_bodies_;
}
std::vector<json> FakeVlmServer::upload_fields() const {
  std::lock_guard lock(mu_);
  return upload_fields_;
}
std::vector<json> FakeVlmServer::batches() const {
  std::lock_guard lock(mu_);
  std::vector<json> out;
  for (const Batch& b : batches_) out.push_back(b.object);
  return out;
}
std::vector<std::string> FakeVlmServer::batch_lines(const std::string& batch_id) const {
  std::lock_guard lock(mu_);
  std::vector<std::string> out;
  for (const Batch& b : batches_)
    if (b.object["id"] == batch_id)
      for (const json& l : b.lines) out.push_back(l.value("custom_id", ""));
  return out;
}

std::string FakeVlmServer::add_file(const std::string& filename, const std::string& purpose,
                                    std::string content) {
  std::string id = "file-" + std::to_string(files_.size() + 1);
  files_[id] = {filename, std::move(content)};
  (void)purpose;
  return id;
}

void FakeVlmServer::advance(std::size_t index) {
  std::vector<json> lines;
  std::string auth;
  FakeBatchFaults faults;
  {
    std::lock_guard lock(mu_);
    Batch& b = batches_[index];
    const std::string status = b.object["status"];
    if (status != "validating" && status != "in_progress" && status != "finalizing") return;
    // Slow states follow the current setting, so that a test can speed a batch up.
    if (b.polls_in_state++ < batch_faults_.polls_per_state) return;
    b.polls_in_state = 0;
    if (status == "validating") {
      if (!b.faults.fail_code.empty()) {
        b.object["status"] = "failed";
        b.object["failed_at"] = now_s();
        b.object["errors"] = {
            {"object", "list"},
            {"data",
             {{{"code", b.faults.fail_code},
               {"message", "the fake server fails this batch (" + b.faults.fail_code + ")"},
               {"param", nullptr},
               {"line", nullptr}}}}};
      } else {
        b.object["status"] = "in_progress";
        b.object["in_progress_at"] = now_s();
      }
      return;
    }
    if (status == "finalizing") {
      b.object["status"] = "completed";
      b.object["completed_at"] = now_s();
      return;
    }
    lines = b.lines;  // in_progress -> answer the lines
    auth = b.auth;
    faults = b.faults;
  }
  const std::size_t answered = faults.expire_half ? lines.size() / 2 : lines.size();
  std::string output, errors;
  int completed = 0, failed = 0;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const json& line = lines[i];
    const std::string custom_id = line.value("custom_id", "");
    json out{{"id", "batch_req_" + std::to_string(i + 1)}, {"custom_id", custom_id}};
    if (i >= answered) {
      out["response"] = nullptr;
      out["error"] = {{"code", "batch_expired"},
                      {"message",
                       "This request could not be executed before the completion window "
                       "expired."}};
      errors += out.dump() + "\n";
      ++failed;
      continue;
    }
    httplib::Response res;
    std::string path =
        line.value("url", "") == "/chat/completions"
            ? "/openai/deployments/" + line["body"].value("model", "") + "/chat/completions"
            : "/v1/chat/completions";
    handle(path, auth, line["body"].dump(), &res);
    json body = json::parse(res.body, nullptr, false);
    out["response"] = {{"status_code", res.status == -1 ? 200 : res.status},
                       {"request_id", "req_" + std::to_string(i + 1)},
                       {"body", body.is_discarded() ? json(res.body) : body}};
    out["error"] = nullptr;
    if (res.status == 200 || res.status == -1) {
      output += out.dump() + "\n";
      ++completed;
    } else {
      errors += out.dump() + "\n";
      ++failed;
    }
  }
  std::lock_guard lock(mu_);
  Batch& b = batches_[index];
  b.object["request_counts"] = {
      {"total", lines.size()}, {"completed", completed}, {"failed", failed}};
  if (!faults.no_output_file) {
    if (!output.empty())
      b.object["output_file_id"] = add_file("output.jsonl", "batch_output", output);
    if (!errors.empty())
      b.object["error_file_id"] = add_file("errors.jsonl", "batch_output", errors);
  }
  if (faults.expire_half) {
    b.object["status"] = "expired";
    b.object["expired_at"] = now_s();
  } else {
    b.object["status"] = "finalizing";
    b.object["finalizing_at"] = now_s();
  }
}

void FakeVlmServer::register_batch_api() {
  auto auth_of = [](const httplib::Request& req) {
    return req.has_header("Authorization") ? req.get_header_value("Authorization")
                                           : req.get_header_value("api-key");
  };
  server_->Post(R"((/v1|/openai)/files)",
                [this, auth_of](const httplib::Request& req, httplib::Response& res) {
                  (void)auth_of;
                  if (hold(req.path, HoldMode::kBefore))
                    return json_error(res, 503, "held and dropped");
                  json fields = json::object();
                  for (const auto& [name, part] : req.files)
                    fields[name] = part.filename.empty() ? json(part.content) : json(part.filename);
                  std::lock_guard lock(mu_);
                  upload_fields_.push_back(fields);
                  if (!req.has_file("file") || !req.has_file("purpose"))
                    return json_error(res, 400, "a file upload needs the fields file and purpose");
                  const auto file = req.get_file_value("file");
                  const std::string purpose = req.get_file_value("purpose").content;
                  if (purpose != "batch") return json_error(res, 400, "purpose must be batch here");
                  ++uploads_;
                  const std::size_t bytes = file.content.size();
                  std::string id = add_file(file.filename, purpose, file.content);
                  res.set_content(json{{"id", id},
                                       {"object", "file"},
                                       {"bytes", bytes},
                                       {"created_at", now_s()},
                                       {"filename", file.filename},
                                       {"purpose", purpose},
                                       {"status", "processed"}}
                                      .dump(),
                                  "application/json");
                });
  server_->Get(R"((/v1|/openai)/files/([^/]+)/content)",
               [this](const httplib::Request& req, httplib::Response& res) {
                 std::lock_guard lock(mu_);
                 auto it = files_.find(req.matches[2].str());
                 if (it == files_.end()) return json_error(res, 404, "no such file");
                 res.set_content(it->second.second, "application/octet-stream");
               });
  server_->Post(R"((/v1|/openai)/batches)", [this, auth_of](const httplib::Request& req,
                                                            httplib::Response& res) {
    if (hold(req.path, HoldMode::kBefore)) return json_error(res, 503, "held and dropped");
    json body = json::parse(req.body, nullptr, false);
    json answer;
    {
      std::lock_guard lock(mu_);
      create_bodies_.push_back(body);
      if (!body.is_object() || !body.contains("input_file_id") ||
          !body["input_file_id"].is_string())
        return json_error(res, 400, "input_file_id missing");
      auto file = files_.find(body["input_file_id"].get<std::string>());
      if (file == files_.end()) return json_error(res, 400, "no such input file");
      const std::string endpoint = body.value("endpoint", "");
      if (endpoint != "/v1/chat/completions" && endpoint != "/chat/completions")
        return json_error(res, 400, "unsupported endpoint " + endpoint);
      if (body.value("completion_window", "") != "24h")
        return json_error(res, 400, "completion_window must be 24h");
      Batch b;
      b.auth = auth_of(req);
      b.faults = batch_faults_;
      batch_faults_ = {.polls_per_state = batch_faults_.polls_per_state};  // one-shot faults
      std::set<std::string> ids;
      std::string duplicate;
      std::istringstream in(file->second.second);
      for (std::string text; std::getline(in, text);) {
        if (text.empty()) continue;
        json line = json::parse(text, nullptr, false);
        if (line.is_discarded() || !line.is_object() || line.value("url", "") != endpoint)
          return json_error(res, 400, "input line is not a request to " + endpoint);
        const std::string id = line.value("custom_id", "");
        if (!ids.insert(id).second) duplicate = id;
        b.lines.push_back(std::move(line));
      }
      if (!duplicate.empty()) b.faults.fail_code = "duplicate_custom_id";
      for (const std::string& id : ids) ++submissions_[id];
      const std::string id = "batch_" + std::to_string(batches_.size() + 1);
      b.object = {{"id", id},
                  {"object", "batch"},
                  {"endpoint", endpoint},
                  {"errors", nullptr},
                  {"input_file_id", body["input_file_id"]},
                  {"completion_window", "24h"},
                  {"status", "validating"},
                  {"created_at", now_s()},
                  {"expires_at", now_s() + 86400},
                  {"request_counts", {{"total", b.lines.size()}, {"completed", 0}, {"failed", 0}}},
                  {"metadata", body.value("metadata", json::object())}};
      answer = b.object;
      batches_.push_back(std::move(b));
    }
    hold(req.path, HoldMode::kAfter);
    res.set_content(answer.dump(), "application/json");
  });
  server_->Get(R"((/v1|/openai)/batches)", [this](const httplib::Request&, httplib::Response& res) {
    std::lock_guard lock(mu_);
    json data = json::array();
    for (auto it = batches_.rbegin(); it != batches_.rend(); ++it) data.push_back(it->object);
    json list{{"object", "list"}, {"data", data}, {"has_more", false}};
    if (!data.empty()) {
      list["first_id"] = data.front()["id"];
      list["last_id"] = data.back()["id"];
    }
    res.set_content(list.dump(), "application/json");
  });
  server_->Get(R"((/v1|/openai)/batches/([^/]+))", [this](const httplib::Request& req,
                                                          httplib::Response& res) {
    std::size_t index = 0;
    {
      std::lock_guard lock(mu_);
      ++batch_polls_;
      while (index < batches_.size() && batches_[index].object["id"] != req.matches[2].str())
        ++index;
      if (index == batches_.size()) return json_error(res, 404, "no such batch");
    }
    advance(index);
    std::lock_guard lock(mu_);
    res.set_content(batches_[index].object.dump(), "application/json");
  });
  server_->Post(R"((/v1|/openai)/batches/([^/]+)/cancel)",
                [this](const httplib::Request& req, httplib::Response& res) {
                  std::lock_guard lock(mu_);
                  for (Batch& b : batches_)
                    if (b.object["id"] == req.matches[2].str()) {
                      const std::string status = b.object["status"];
                      if (status == "completed" || status == "failed" || status == "expired")
                        return json_error(res, 409, "batch is " + status);
                      b.object["status"] = "cancelled";
                      b.object["cancelled_at"] = now_s();
                      res.set_content(b.object.dump(), "application/json");
                      return;
                    }
                  json_error(res, 404, "no such batch");
                });
}

}  // namespace rar::test
