// Before and after a run: its fingerprint, the pre-flight checks, and the summary of what
// an invocation did.
#include <fmt/format.h>

#include <algorithm>

#include "rar/log.hpp"
#include "rar/retrieval.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {

using json = nlohmann::json;

std::string RunFingerprint::hex() const {
  return sha256_hex(json{
      {"model", model},
      {"temperature", temperature},
      {"max_tokens", max_tokens},
      {"top_p", top_p},
      {"seed", seed ? json(*seed) : json()},
      {"json_schema", json_schema},
      {"images", {images.format, images.max_side, images.quality, images.detail}},
      {"dpi", dpi},
      {"rag", {rag_retriever, rag_query, clip_model}},
      {"prompts",
       prompts_digest}}.dump());
}

RunFingerprint run_fingerprint(const EndpointOptions& endpoint, const MaterialOptions& materials,
                               const std::vector<RunConfig>& configs,
                               const std::string& prompts_digest) {
  RunFingerprint fp;
  fp.model = endpoint.model;
  fp.temperature = endpoint.temperature;
  fp.top_p = endpoint.top_p;
  fp.max_tokens = endpoint.max_tokens;
  fp.seed = endpoint.seed;
  fp.json_schema = endpoint.json_schema;
  fp.images = endpoint.images;
  fp.dpi = materials.dpi;
  // The example retriever shapes only the configs that retrieve examples.
  const bool examples = std::any_of(configs.begin(), configs.end(), [](const RunConfig& c) {
    const MethodSpec* spec = find_method(c.method.method);
    return spec && spec->uses_example_retrieval;
  });
  if (examples) {
    fp.rag_retriever = materials.rag_retriever;
    fp.rag_query = materials.rag_query;
    const RetrieverSpec* spec = find_retriever(materials.rag_retriever);
    if (spec && spec->needs_weights)
      fp.clip_model =
          (materials.clip_model.empty() ? default_clip_model_path() : materials.clip_model)
              .string();
  }
  fp.prompts_digest = prompts_digest;
  return fp;
}

std::map<std::string, ConfigSettings> config_fingerprints(const EndpointOptions& endpoint,
                                                          const MaterialOptions& materials,
                                                          const std::vector<RunConfig>& configs,
                                                          const PromptSet& prompts) {
  std::map<std::string, ConfigSettings> out;
  for (const RunConfig& c : configs) {
    const MethodSpec* spec = find_method(c.method.method);
    if (!spec) continue;  // an offline predictor asks nothing
    const TaskSpec* task = find_task(c.method.task);
    if (!task) continue;  // expand_run_configs refuses it
    // Connections' templates are PromptSet::templates_of's, so its configs keep their ids
    // and fingerprints.
    std::vector<std::string> templates = task->templates_of(*spec);
    json s{{"model", endpoint.model},
           {"temperature", endpoint.temperature},
           {"top_p", endpoint.top_p},
           {"max_tokens", endpoint.max_tokens},
           {"seed", endpoint.seed ? json(*endpoint.seed) : json()},
           {"json_schema", endpoint.json_schema},
           {"images",
            {{"format", endpoint.images.format},
             {"max_side", endpoint.images.max_side},
             {"quality", endpoint.images.quality},
             {"detail", endpoint.images.detail}}},
           {"dpi", materials.dpi}};
    // Only when sent: the settings (and fingerprints) of runs without it are unchanged.
    if (!endpoint.reasoning_effort.empty()) s["reasoning_effort"] = endpoint.reasoning_effort;
    if (spec->uses_example_retrieval) {
      s["rag_retriever"] = materials.rag_retriever;
      s["rag_query"] = materials.rag_query;
      const RetrieverSpec* r = find_retriever(materials.rag_retriever);
      if (r && r->needs_weights)
        s["clip_model"] =
            (materials.clip_model.empty() ? default_clip_model_path() : materials.clip_model)
                .string();
      if (materials.rag_query == "text") templates.push_back("clip_query");
    }
    s["prompts"] = prompts.digest_of(templates, task->response_format);
    out[c.id()] = std::move(s);
  }
  return out;
}

std::string settings_hex(const ConfigSettings& settings) { return sha256_hex(settings.dump()); }

void check_resumable(const RunRecord& earlier, const std::string& file,
                     const std::map<std::string, ConfigSettings>& now,
                     const std::string& now_legacy, const std::string& advice) {
  if (earlier.fingerprints.empty()) {  // written before fingerprints were per config
    const std::string& fp = earlier.fingerprint;
    if (!now_legacy.empty() && !fp.empty() && fp != now_legacy)
      throw DataError(file +
                      ": written with other model/sampling/image/prompt settings (fingerprint " +
                      fp.substr(0, 12) + ", now " + now_legacy.substr(0, 12) + "); " + advice);
    return;
  }
  for (const auto& [config, settings] : now) {
    auto it = earlier.fingerprints.find(config);
    if (it == earlier.fingerprints.end()) continue;
    const json& before = it->second.settings;
    if (before == settings) continue;
    std::string changed;
    auto note = [&](const std::string& key, const json& a, const json& b) {
      changed += fmt::format("{}{} {} -> {}", changed.empty() ? "" : ", ", key,
                             key == "prompts" ? a.dump().substr(0, 13) + "\"" : a.dump(),
                             key == "prompts" ? b.dump().substr(0, 13) + "\"" : b.dump());
    };
    for (auto b = before.begin(); b != before.end(); ++b)
      if (!settings.contains(b.key()) || settings[b.key()] != b.value())
        note(b.key(), b.value(), settings.value(b.key(), json()));
    for (auto a = settings.begin(); a != settings.end(); ++a)
      if (!before.contains(a.key())) note(a.key(), json(), a.value());
    throw DataError(fmt::format("{}: config {} was asked with other settings ({}{}); {}", file,
                                config, changed,
                                changed.find("prompts") != std::string::npos
                                    ? "; prompts is the digest of the templates it renders"
                                    : "",
                                advice));
  }
}

void preflight(VlmClient& client, MaterialSource& materials, const std::vector<RunConfig>& configs,
               bool quiet, bool check_endpoint) {
  if (check_endpoint) {
    const EndpointCheck check = client.check_endpoint();
    if (!check.ok)
      throw std::runtime_error("pre-flight (" + check.how + " at " + client.options().base_url +
                               "): " + check.error + "; nothing was run");
    if (!quiet)
      rar::log::info("pre-flight: {} answered in {:.2f} s{}", client.options().base_url,
                     check.seconds,
                     check.models.empty() ? "" : " (serves " + check.models.front() + ")");
  }
  for (const RunConfig& c : configs) {
    if (!c.needs_endpoint()) continue;
    try {
      materials.prepare(c.method);
    } catch (const SetupError& e) {
      throw SetupError(c.id() + ": " + e.what());
    }
  }
}

double quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  double pos = std::clamp(q, 0.0, 1.0) * static_cast<double>(values.size() - 1);
  auto lo = static_cast<std::size_t>(pos);
  std::size_t hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (values[hi] - values[lo]) * (pos - static_cast<double>(lo));
}

std::string run_summary_text(const RunTotals& t) {
  std::string out = fmt::format(
      "{} of {} (config, item) pairs done now, {} resumed; ok {}, parse errors {}, truncated "
      "{}, API errors {}, setup errors {}, skipped {}\n",
      t.done, t.planned, t.resumed, t.ok, t.parse_errors, t.truncated, t.api_errors, t.setup_errors,
      t.skipped);
  if (t.billed_answers + t.cache_hits > 0)
    out += fmt::format(
        "billed now: {} answers from the server, {} prompt tokens ({} of them cached by the "
        "server) + {} completion tokens, ${:.4f} at {}; {} cache hits (list price "
        "${:.4f}, not billed now)\n",
        t.billed_answers, t.billed_prompt_tokens, t.billed_cached_prompt_tokens,
        t.billed_completion_tokens, t.billed_cost_usd,
        t.billed_batch_answers > 0
            ? fmt::format("batch price ({} of them batch answers)", t.billed_batch_answers)
            : std::string("list price"),
        t.cache_hits, t.cache_hits_cost_usd);
  out += fmt::format(
      "model latency p50 {:.2f} s, p95 {:.2f} s over {} answers; wall time {:.1f} s\n",
      quantile(t.latencies_s, 0.5), quantile(t.latencies_s, 0.95), t.latencies_s.size(), t.wall_s);
  if (t.rate && (t.rate->adaptive || t.rate->status_429 > 0 || t.rate->bound != "none"))
    out += t.rate->text() + "\n";
  if (t.billed_reasoning_tokens > 0)
    out += fmt::format(
        "{} of the {} completion tokens billed were reasoning tokens (billed as output, "
        "counted once)\n",
        t.billed_reasoning_tokens, t.billed_completion_tokens);
  if (t.truncated > 0)
    out += fmt::format(
        "{} answers were cut at --max-tokens: scored on what they hold, asked again on resume "
        "(raise --max-tokens to let them finish)\n",
        t.truncated);
  return out;
}

}  // namespace rar
