// The one table of `rar-eval run` settings and what is derived from it in this layer:
// parsing and checking values, the run line's typed `config`, the --config keys and the
// dry render of the prompt templates.
#include "rar/run_settings.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "rar/retrieval.hpp"
#include "rar/runner.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// A comma list as the flags take it ("a, b,,c" -> a, b, c).
std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (pos <= s.size()) {
    std::size_t comma = s.find(',', pos);
    std::string tok = s.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    while (!tok.empty() && (tok.front() == ' ' || tok.front() == '\t')) tok.erase(0, 1);
    while (!tok.empty() && (tok.back() == ' ' || tok.back() == '\t')) tok.pop_back();
    if (!tok.empty()) out.push_back(tok);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return out;
}

std::string joined(const std::vector<std::string>& v, const std::string& sep = ", ") {
  std::string out;
  for (const std::string& s : v) out += (out.empty() ? "" : sep) + s;
  return out;
}

std::string number_text(double v) {
  if (std::isinf(v)) return v < 0 ? "-inf" : "inf";
  return fmt::format("{}", v);
}

// The registry's method names that `keep` selects: "a, b and c".
template <typename Keep>
std::string method_names_where(Keep keep) {
  std::vector<std::string> names;
  for (const MethodSpec& m : method_registry())
    if (keep(m)) names.push_back(m.name);
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i)
    out += (i == 0 ? "" : i + 1 == names.size() ? " and " : ", ") + names[i];
  return out;
}

std::vector<RunSetting> make_table() {
  // Entry builders: the name, type, where the value lives, help; then the rest by field.
#define REF(expr) [](RunSettings& s) -> SettingRef { return &s.expr; }
  using T = SettingType;
  auto choices = [](std::vector<std::string> v) { return [v = std::move(v)] { return v; }; };
  std::vector<RunSetting> t;
  auto add = [&t](std::string name, SettingType type, SettingRef (*ref)(RunSettings&),
                  std::string help) -> RunSetting& {
    RunSetting s{.name = std::move(name), .type = type, .ref = ref, .help = std::move(help)};
    t.push_back(std::move(s));
    return t.back();
  };

  add("method", T::kTextList, REF(methods), [] {
    std::string names, summaries;
    for (const MethodSpec& m : method_registry()) {
      names += m.name + ", ";
      summaries += "\n  " + m.name + ": " + m.summary;
    }
    return "Comma list of methods (" + names +
           "all) and/or offline predictors (complete, chain, star, ...); default: the offline "
           "predictors. The methods retrieve:" +
           summaries;
  }());
  {
    RunSetting& s = add("task", T::kTextList, REF(tasks), [] {
      std::string text =
          "Comma list of tasks the methods are asked (offline predictors answer "
          "connections):";
      for (const TaskSpec& t : task_registry())
        text += "\n  " + t.name + ": " + t.summary +
                (t.id_prefix.empty() ? "" : " (config ids " + t.id_prefix + "METHOD)");
      return text;
    }());
    s.choices = [] { return task_names(); }, s.non_empty = true, s.shapes = Shapes::kVlm;
    s.not_fingerprinted = "the task is part of the config id (tree/full-manual)";
  }
  add("items", T::kTextList, REF(items),
      "Comma list of Category/name items and/or whole categories (Chair,Table), or all")
      .non_empty = true;
  {
    RunSetting& s = add("limit", T::kInt, REF(limit),
                        "Only the first N of the selected items, in dataset order (0: all)");
    s.min = 0;
  }
  {
    RunSetting& s = add("k", T::kIntList, REF(ks), method_names_where([](const MethodSpec& m) {
                                                     return m.takes_k;
                                                   }) + ": comma list of k (retrieved examples)");
    s.min = 1, s.max = 100, s.non_empty = true, s.shapes = Shapes::kTakesK;
    s.not_fingerprinted = "k is part of the config id (rag-images/k=3/within)";
  }
  {
    RunSetting& s = add("retrieval", T::kTextList, REF(retrieval),
                        method_names_where([](const MethodSpec& m) { return m.takes_scope; }) +
                            ": comma list of within, cross");
    s.choices = choices({"within", "cross"}), s.non_empty = true, s.shapes = Shapes::kTakesScope;
    s.not_fingerprinted = "the scope is part of the config id (rag-images/k=3/within)";
  }
  add("shard", T::kShard, REF(shard), "Run only shard i of n (0-based), e.g. 0/4").value_name =
      "i/n";
  add("no-prepare", T::kBool, REF(no_prepare),
      "With no endpoint and no --method: skip rendering manual pages and overviews");
  add("out", T::kPath, REF(out), "Results dir (results.jsonl, tables.md, summary.json)");
  add("progress", T::kText, REF(progress), "auto (bar on a terminal), bar or plain").choices =
      choices({"auto", "bar", "plain"});
  {
    RunSetting& s =
        add("prompts", T::kPath, REF(prompts),
            "Prompt templates dir (default: $RAR_PROMPTS_DIR, else prompts/ beside the binary or "
            "in ../share/rar-eval/, else the source tree's)");
    s.shapes = Shapes::kVlm, s.fingerprint = "prompts";  // the digest of what it holds
  }

  // The endpoint flags, which `sim --closed-loop` takes too.
  auto ep = [&](std::string name, SettingType type, SettingRef (*ref)(RunSettings&),
                std::string help) -> RunSetting& {
    RunSetting& s = add(std::move(name), type, ref, std::move(help));
    s.endpoint = true;
    return s;
  };
  ep("base-url", T::kText, REF(endpoint.base_url),
     "OpenAI-compatible base URL, e.g. https://api.openai.com/v1")
      .not_fingerprinted = "the same model served elsewhere answers the same requests";
  {
    RunSetting& s = ep("model", T::kText, REF(endpoint.model),
                       "Model name (Azure: also the default deployment)");
    s.shapes = Shapes::kVlm, s.fingerprint = "model";
  }
  ep("api-key-env", T::kText, REF(endpoint.api_key_env),
     "NAME of the environment variable holding the API key (never the key)");
  ep("azure", T::kBool, REF(endpoint.azure),
     "Azure OpenAI style: deployment URL, api-version, api-key header");
  ep("azure-deployment", T::kText, REF(endpoint.azure_deployment),
     "Azure deployment (default: --model)");
  ep("azure-api-version", T::kText, REF(endpoint.azure_api_version), "Azure api-version");
  {
    RunSetting& s = ep("temperature", T::kReal, REF(endpoint.temperature), "Sampling temperature");
    s.min = 0, s.max = 2, s.shapes = Shapes::kVlm, s.fingerprint = "temperature";
  }
  {
    RunSetting& s = ep("max-tokens", T::kInt, REF(endpoint.max_tokens), "Answer token limit");
    s.min = 1, s.max = 1 << 20, s.shapes = Shapes::kVlm, s.fingerprint = "max_tokens";
  }
  {
    RunSetting& s = ep("max-tokens-field", T::kText, REF(endpoint.max_tokens_field),
                       "Request field for --max-tokens: max_tokens, or max_completion_tokens "
                       "(newer OpenAI models reject max_tokens)");
    s.choices = choices({"max_tokens", "max_completion_tokens"});
    s.shapes = Shapes::kVlm;
    s.not_fingerprinted = "the same limit under either name is the same request";
  }
  {
    RunSetting& s = ep("top-p", T::kReal, REF(endpoint.top_p), "Nucleus sampling");
    s.min = 0, s.max = 1, s.shapes = Shapes::kVlm, s.fingerprint = "top_p";
  }
  {
    RunSetting& s = ep("reasoning-effort", T::kText, REF(endpoint.reasoning_effort),
                       "Reasoning models (o-series, gpt-5): low, medium or high, sent as "
                       "reasoning_effort; default: not sent");
    s.choices = choices({"low", "medium", "high"}), s.unset_ok = true;
    s.shapes = Shapes::kVlm, s.fingerprint = "reasoning_effort";  // only when set
  }
  {
    RunSetting& s = ep("timeout", T::kReal, REF(endpoint.timeout_s),
                       "Seconds per HTTP request; with --stream, the longest silence between "
                       "chunks");
    s.min = 0, s.min_open = true, s.max = 86400;
  }
  ep("stream", T::kBool, REF(endpoint.stream),
     "Stream answers (server-sent events, usage from the last chunk), so that a long "
     "generation is not cut by --timeout");
  {
    RunSetting& s =
        ep("connect-timeout", T::kReal, REF(endpoint.connect_timeout_s), "Seconds to connect");
    s.min = 0, s.min_open = true, s.max = 3600;
  }
  ep("ca-bundle", T::kText, REF(endpoint.ca_bundle),
     "PEM file of CA certificates to trust instead of the system store")
      .value_name = "PEM";
  ep("insecure", T::kBool, REF(endpoint.insecure),
     "Do not verify the server's TLS certificate (self-signed test servers only; warned "
     "about and recorded in the results)");
  {
    RunSetting& s =
        ep("max-retries", T::kInt, REF(endpoint.max_retries), "Retries on 429/5xx/network errors");
    s.min = 0, s.max = 100;
  }
  {
    RunSetting& s = ep("backoff-initial", T::kReal, REF(endpoint.backoff_initial_s),
                       "First backoff, seconds (doubles)");
    s.min = 0, s.max = 3600;
  }
  {
    RunSetting& s =
        ep("backoff-max", T::kReal, REF(endpoint.backoff_max_s), "Longest backoff, seconds");
    s.min = 0, s.max = 86400;
  }
  {
    RunSetting& s = ep("concurrency", T::kText, REF(concurrency),
                       "Requests in flight (and items worked on) at once: N (1..1024), or "
                       "auto[:START:MIN:MAX] (adaptive to 429s and x-ratelimit-* headers; "
                       "auto = auto:8:1:64)");
    s.value_name = "N|auto";
  }
  {
    RunSetting& s = ep("rpm", T::kReal, REF(endpoint.rpm), "Requests per minute limit (0: none)");
    s.min = 0;
  }
  {
    RunSetting& s = ep("tpm", T::kReal, REF(endpoint.tpm), "Tokens per minute limit (0: none)");
    s.min = 0;
  }
  {
    RunSetting& s = ep("image-format", T::kText, REF(endpoint.images.format), "jpeg or png");
    s.choices = choices({"jpeg", "png"}), s.shapes = Shapes::kVlm, s.fingerprint = "images.format";
  }
  {
    RunSetting& s = ep("image-max-side", T::kInt, REF(endpoint.images.max_side),
                       "Longest image side sent, pixels");
    s.min = 64, s.max = 8192, s.shapes = Shapes::kVlm, s.fingerprint = "images.max_side";
  }
  {
    RunSetting& s = ep("image-quality", T::kInt, REF(endpoint.images.quality), "JPEG quality");
    s.min = 1, s.max = 100, s.shapes = Shapes::kVlm, s.fingerprint = "images.quality";
  }
  {
    RunSetting& s =
        ep("detail", T::kText, REF(endpoint.images.detail), "Image detail: low, high or auto");
    s.choices = choices({"low", "high", "auto"}), s.shapes = Shapes::kVlm;
    s.fingerprint = "images.detail";
  }

  {
    RunSetting& s = add("seed", T::kInt, REF(seed), "Sampling seed sent to the server (-1: none)");
    s.min = -1, s.shapes = Shapes::kVlm, s.fingerprint = "seed";
  }
  {
    RunSetting& s = add("samples", T::kInt, REF(samples),
                        "Ask each (config, item) this many times (samples 0..N-1; with --seed, "
                        "sample i is sent seed + i); the tables add mean F1 over samples, "
                        "majority vote and best-of-N");
    s.min = 1, s.max = 1000, s.shapes = Shapes::kVlm;
    s.not_fingerprinted =
        "each sample is its own request: the sample index is in its cache key and its results "
        "line, so a run resumed with more samples asks only the new ones";
  }
  {
    RunSetting& s = add("no-json-schema", T::kBool, REF(no_json_schema),
                        "Do not send the JSON-schema response_format (for servers that reject it)");
    s.shapes = Shapes::kVlm, s.fingerprint = "json_schema";
  }
  {
    RunSetting& s = add("max-cost", T::kReal, REF(max_cost),
                        "Cost cap in USD (0: none): the run does not start when its estimate is "
                        "above it (unless --yes), and stops, resumable, when the answers billed "
                        "reach it (exit 1); needs the model's price");
    s.min = 0, s.value_name = "USD";
  }
  add("yes", T::kBool, REF(yes), "Start even when the cost estimate is above --max-cost");
  {
    RunSetting& s = add("max-consecutive-errors", T::kInt, REF(max_consecutive_errors),
                        "Stop the run (keeping what is done) after this many pairs in a row end "
                        "in an API error; 0: never");
    s.min = 0;
  }
  add("batch", T::kBool, REF(batch),
      "Send the requests as OpenAI Batch API batches (half price, answered within 24 h); "
      "a journal in --out re-attaches a killed run to its batches");
  add("batch-cancel", T::kBool, REF(batch_cancel),
      "Cancel the live batches of --out's batch journal, then stop");
  add("batch-export", T::kPath, REF(batch_export),
      "Write the requests not yet answered as Batch API JSONL to FILE (for vLLM run-batch or "
      "an upload by hand) and send nothing")
      .value_name = "FILE";
  add("batch-import", T::kPath, REF(batch_import),
      "Read the answers from a Batch API / vLLM run-batch output FILE instead of asking")
      .value_name = "FILE";
  {
    RunSetting& s = add("batch-max-lines", T::kInt, REF(batch_max_lines),
                        "Requests per batch input file at most");
    s.min = 1, s.max = 50000;
  }
  {
    RunSetting& s = add("batch-max-bytes", T::kInt, REF(batch_max_bytes),
                        "Bytes per batch input file at most (base64 pages make this bind first)");
    s.min = 1024, s.max = 200'000'000;
  }
  {
    RunSetting& s = add("batch-poll", T::kReal, REF(batch_poll_s),
                        "Seconds before the first poll of a batch (then x1.5 each poll)");
    s.min = 0, s.min_open = true, s.max = 3600;
  }
  {
    RunSetting& s = add("batch-poll-max", T::kReal, REF(batch_poll_max_s),
                        "Longest wait between two polls of a batch, seconds");
    s.min = 0, s.min_open = true, s.max = 3600;
  }
  add("cache", T::kPath, REF(cache), "Response cache file (default: <work>/vlm-cache.sqlite)");
  add("no-cache", T::kBool, REF(no_cache), "Neither read nor write the response cache");
  add("refresh", T::kBool, REF(refresh), "Ask the model again and overwrite cached answers");
  {
    RunSetting& s =
        add("dpi", T::kInt, REF(dpi), "Manual page rendering resolution, dots per inch");
    s.min = 36, s.max = 600, s.shapes = Shapes::kVlm, s.fingerprint = "dpi";
  }
  {
    RunSetting& s = add("rag-retriever", T::kText, REF(rag_retriever), [] {
      std::string help = "rag-images retriever:";
      for (const RetrieverSpec& r : retriever_registry())
        if (r.examples) help += " " + r.name + " (" + r.summary + ")";
      return help;
    }());
    s.choices = [] { return retriever_names(/*examples_only=*/true); };
    s.shapes = Shapes::kExamples, s.fingerprint = "rag_retriever";
  }
  {
    RunSetting& s = add("rag-query", T::kText, REF(rag_query),
                        "rag-images query: text (CLIP) or overview image");
    s.choices = choices({"text", "overview"}), s.shapes = Shapes::kExamples;
    s.fingerprint = "rag_query";
  }
  {
    RunSetting& s = add("clip-model", T::kPath, REF(clip_model),
                        "CLIP TorchScript checkpoint (tools/fetch-clip.sh)");
    s.shapes = Shapes::kExamples, s.fingerprint = "clip_model";  // with --rag-retriever clip
  }
  {
    RunSetting& s = add("clip-vocab", T::kPath, REF(clip_vocab), "CLIP BPE vocabulary");
    s.shapes = Shapes::kExamples;
    s.not_fingerprinted =
        "the vocabulary belongs to the checkpoint (--clip-model), which is fingerprinted";
  }
#undef REF
  return t;
}

// The element text of a list, or the value of a scalar, checked against the entry.
void check_number(const RunSetting& e, double v, const std::string& given) {
  const bool low = e.min_open ? !(v > e.min) : !(v >= e.min);
  if (low || !(v <= e.max))
    throw SettingError(
        fmt::format("{}: {} is out of range (valid: {})", e.flag(), given, e.valid_text()));
}

void check_choice(const RunSetting& e, const std::string& v) {
  if (!e.choices || (e.unset_ok && v.empty())) return;
  const std::vector<std::string> allowed = e.choices();
  if (std::find(allowed.begin(), allowed.end(), v) == allowed.end())
    throw SettingError(
        fmt::format("{}: '{}' is not allowed (valid: {})", e.flag(), v, e.valid_text()));
}

long long parse_integer(const RunSetting& e, const std::string& text) {
  std::size_t end = 0;
  long long v = 0;
  try {
    v = std::stoll(text, &end);
  } catch (const std::exception&) {
    end = 0;
  }
  if (text.empty() || end != text.size())
    throw SettingError(fmt::format("{}: '{}' is not an integer", e.flag(), text));
  return v;
}

double parse_real(const RunSetting& e, const std::string& text) {
  std::size_t end = 0;
  double v = 0;
  try {
    v = std::stod(text, &end);
  } catch (const std::exception&) {
    end = 0;
  }
  if (text.empty() || end != text.size() || !std::isfinite(v))
    throw SettingError(fmt::format("{}: '{}' is not a number", e.flag(), text));
  return v;
}

template <class... F>
struct Overload : F... {
  using F::operator()...;
};
template <class... F>
Overload(F...) -> Overload<F...>;

}  // namespace

std::string to_string(SettingType t) {
  switch (t) {
    case SettingType::kBool:
      return "bool";
    case SettingType::kInt:
      return "int";
    case SettingType::kReal:
      return "real";
    case SettingType::kText:
      return "text";
    case SettingType::kPath:
      return "path";
    case SettingType::kIntList:
      return "int list";
    case SettingType::kTextList:
      return "text list";
    case SettingType::kShard:
      return "shard";
  }
  return "?";
}

std::string RunSetting::valid_text() const {
  std::string out;
  if (choices) out = "one of " + joined(choices()) + (unset_ok ? " (or empty: not sent)" : "");
  const bool has_min = std::isfinite(min), has_max = std::isfinite(max);
  if (has_min && has_max && !min_open)
    out = number_text(min) + ".." + number_text(max);
  else if (has_min && has_max)
    out = "> " + number_text(min) + " and <= " + number_text(max);
  else if (has_min)
    out = (min_open ? "> " : ">= ") + number_text(min);
  else if (has_max)
    out = "<= " + number_text(max);
  if (type == SettingType::kShard) out = "i/n with 0 <= i < n";
  if (non_empty) out = out.empty() ? "a non-empty list" : "a non-empty list, each " + out;
  return out;
}

const std::vector<RunSetting>& run_settings_table() {
  static const std::vector<RunSetting> table = make_table();
  return table;
}

const RunSetting* find_run_setting(const std::string& name) {
  for (const RunSetting& s : run_settings_table())
    if (s.name == name) return &s;
  return nullptr;
}

void check_run_setting(const RunSetting& e, RunSettings& s) {
  std::visit(
      Overload{
          [&](bool*) {},
          [&](int* v) { check_number(e, *v, std::to_string(*v)); },
          [&](long* v) { check_number(e, static_cast<double>(*v), std::to_string(*v)); },
          [&](double* v) { check_number(e, *v, number_text(*v)); },
          [&](std::string* v) {
            check_choice(e, *v);
            if (v == &s.concurrency) {  // N or auto[:START:MIN:MAX]
              EndpointOptions parsed;
              parse_concurrency(*v, parsed);
            }
          },
          [&](fs::path*) {},
          [&](std::vector<int>* v) {
            if (e.non_empty && v->empty())
              throw SettingError(
                  e.flag() +
                  ": the list is empty (an empty shell variable?); valid: " + e.valid_text());
            for (int i : *v) check_number(e, i, std::to_string(i));
          },
          [&](std::vector<std::string>* v) {
            if (e.non_empty && v->empty())
              throw SettingError(
                  e.flag() +
                  ": the list is empty (an empty shell variable?); valid: " + e.valid_text());
            for (const std::string& x : *v) check_choice(e, x);
          },
          [&](std::optional<Shard>* v) {
            if (*v && !((*v)->index >= 0 && (*v)->index < (*v)->count))
              throw SettingError(e.flag() + ": out of range (valid: " + e.valid_text() + ")");
          },
      },
      e.ref(s));
}

void set_run_setting(const RunSetting& e, const std::string& text, RunSettings& s) {
  auto to_int = [&](const std::string& x) {
    long long v = parse_integer(e, x);
    check_number(e, static_cast<double>(v), x);
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
      throw SettingError(fmt::format("{}: {} is out of range", e.flag(), x));
    return static_cast<int>(v);
  };
  std::visit(
      Overload{
          [&](bool* v) {
            if (text != "true" && text != "false")
              throw SettingError(e.flag() + ": must be true or false");
            *v = text == "true";
          },
          [&](int* v) { *v = to_int(text); },
          [&](long* v) {
            long long x = parse_integer(e, text);
            check_number(e, static_cast<double>(x), text);
            *v = static_cast<long>(x);
          },
          [&](double* v) { *v = parse_real(e, text); },
          [&](std::string* v) { *v = text; },
          [&](fs::path* v) { *v = text; },
          [&](std::vector<int>* v) {
            std::vector<int> out;
            for (const std::string& x : split_commas(text)) out.push_back(to_int(x));
            *v = std::move(out);
          },
          [&](std::vector<std::string>* v) { *v = split_commas(text); },
          [&](std::optional<Shard>* v) {
            if (text.empty()) {
              v->reset();
              return;
            }
            try {
              auto [i, n] = parse_shard(text);
              *v = Shard{i, n};
            } catch (const std::invalid_argument& ex) {
              throw SettingError(e.flag() + ": " + ex.what() + " (valid: " + e.valid_text() + ")");
            }
          },
      },
      e.ref(s));
  check_run_setting(e, s);
}

void check_run_settings(RunSettings& s) {
  for (const RunSetting& e : run_settings_table()) check_run_setting(e, s);
  if (s.no_cache && s.refresh) throw SettingError("--no-cache and --refresh exclude each other");
  if (s.batch_mode() && s.endpoint.stream)
    throw SettingError(
        "--stream and the --batch flags exclude each other (a batch answer is "
        "never streamed)");
  if (!s.batch_export.empty() && !s.batch_import.empty())
    throw SettingError("--batch-export and --batch-import exclude each other");
  if (s.batch_cancel && (!s.batch_export.empty() || !s.batch_import.empty()))
    throw SettingError(
        "--batch-cancel cancels the journal's batches; it takes no "
        "--batch-export or --batch-import");
}

std::string run_setting_text(const RunSetting& e, RunSettings& s) {
  return std::visit(Overload{
                        [](bool* v) -> std::string { return *v ? "true" : "false"; },
                        [](int* v) -> std::string { return std::to_string(*v); },
                        [](long* v) -> std::string { return std::to_string(*v); },
                        [](double* v) -> std::string { return number_text(*v); },
                        [](std::string* v) -> std::string { return *v; },
                        [](fs::path* v) -> std::string { return v->string(); },
                        [](std::vector<int>* v) -> std::string {
                          std::string out;
                          for (int i : *v) out += (out.empty() ? "" : ",") + std::to_string(i);
                          return out;
                        },
                        [](std::vector<std::string>* v) -> std::string { return joined(*v, ","); },
                        [](std::optional<Shard>* v) -> std::string {
                          return *v ? fmt::format("{}/{}", (*v)->index, (*v)->count) : "";
                        },
                    },
                    e.ref(s));
}

json run_setting_json(const RunSetting& e, RunSettings& s) {
  return std::visit(Overload{
                        [](bool* v) -> json { return *v; },
                        [](int* v) -> json { return *v; },
                        [](long* v) -> json { return *v; },
                        [](double* v) -> json { return *v; },
                        [](std::string* v) -> json { return *v; },
                        [](fs::path* v) -> json { return v->string(); },
                        [](std::vector<int>* v) -> json { return *v; },
                        [](std::vector<std::string>* v) -> json { return *v; },
                        [](std::optional<Shard>* v) -> json {
                          if (!*v) return nullptr;
                          return {{"index", (*v)->index}, {"count", (*v)->count}};
                        },
                    },
                    e.ref(s));
}

json run_settings_json(RunSettings& s) {
  json cfg = json::object();
  for (const RunSetting& e : run_settings_table()) cfg[e.name] = run_setting_json(e, s);
  json prices = json::object();
  for (const auto& [model, p] : s.endpoint.prices)
    prices[model] = {{"input_per_mtok", p.input_per_mtok},
                     {"output_per_mtok", p.output_per_mtok},
                     {"cached_input_per_mtok",
                      p.cached_input_per_mtok < 0 ? json() : json(p.cached_input_per_mtok)},
                     {"batch_input_per_mtok",
                      p.batch_input_per_mtok < 0 ? json() : json(p.batch_input_per_mtok)},
                     {"batch_output_per_mtok",
                      p.batch_output_per_mtok < 0 ? json() : json(p.batch_output_per_mtok)}};
  cfg["prices"] = prices;
  return cfg;
}

void apply_run_config_file(const RunConfigFile& file, const std::string& source,
                           const std::function<bool(const RunSetting&)>& given, RunSettings& s) {
  for (const auto& [model, p] : file.prices)
    s.endpoint.prices[model] = Price{p.input_per_mtok, p.output_per_mtok, p.cached_input_per_mtok,
                                     p.batch_input_per_mtok, p.batch_output_per_mtok};
  for (const ConfigSetting& c : file.settings) {
    const std::string where = fmt::format("{}:{}: {}", source, c.line, c.key);
    const RunSetting* e = find_run_setting(c.key);
    if (!e)
      throw SettingError(where +
                         ": unknown key (keys are the long flags of 'rar-eval run', without --)");
    if (given && given(*e)) continue;  // the command line wins
    if (e->type == SettingType::kBool) {
      if (!c.is_bool) throw SettingError(where + ": must be true or false");
      if (c.value == "false") continue;  // as a flag not given
    } else if (c.is_bool) {
      throw SettingError(where + ": takes a value, not true/false");
    }
    try {
      set_run_setting(*e, c.value, s);
    } catch (const SettingError& ex) {
      throw SettingError(where + ": " + ex.what());
    }
  }
}

MaterialOptions run_materials(const RunSettings& s, const fs::path& work_dir) {
  MaterialOptions mo;
  mo.work_dir = work_dir;
  mo.dpi = s.dpi;
  mo.rag_retriever = s.rag_retriever;
  mo.rag_query = s.rag_query;
  mo.clip_model = s.clip_model;
  mo.clip_vocab = s.clip_vocab;
  return mo;
}

void parse_concurrency(const std::string& text, EndpointOptions& e) {
  auto bad = [&](const std::string& why) {
    return SettingError(
        fmt::format("--concurrency: '{}' {} (valid: N in 1..1024, or auto[:START:MIN:MAX] with "
                    "1 <= MIN <= START <= MAX <= 1024)",
                    text, why));
  };
  auto number = [&](const std::string& t) {
    std::size_t used = 0;
    int v = 0;
    try {
      v = std::stoi(t, &used);
    } catch (const std::exception&) {
      throw bad("is not a number");
    }
    if (used != t.size() || v < 1 || v > 1024) throw bad("is out of range");
    return v;
  };
  if (text.rfind("auto", 0) != 0) {
    e.adaptive = false;
    e.concurrency = number(text);
    return;
  }
  e.adaptive = true;
  e.concurrency = 8, e.concurrency_min = 1, e.concurrency_max = 64;
  if (text == "auto") return;
  std::vector<std::string> parts;
  std::size_t pos = 5;
  if (text.size() < 6 || text[4] != ':') throw bad("is not auto:START:MIN:MAX");
  while (true) {
    std::size_t colon = text.find(':', pos);
    parts.push_back(text.substr(pos, colon == std::string::npos ? std::string::npos : colon - pos));
    if (colon == std::string::npos) break;
    pos = colon + 1;
  }
  if (parts.size() != 3) throw bad("is not auto:START:MIN:MAX");
  e.concurrency = number(parts[0]);
  e.concurrency_min = number(parts[1]);
  e.concurrency_max = number(parts[2]);
  if (!(e.concurrency_min <= e.concurrency && e.concurrency <= e.concurrency_max))
    throw bad("needs MIN <= START <= MAX");
}

EndpointOptions run_endpoint(const RunSettings& s) {
  EndpointOptions e = s.endpoint;
  parse_concurrency(s.concurrency, e);
  // --batch-export and --batch-import ask no endpoint (a GPU cluster with none): the
  // client is made without one and never sends.
  if (e.base_url.empty() && (!s.batch_export.empty() || !s.batch_import.empty()))
    e.base_url = "offline:no-endpoint";
  if (s.seed >= 0) e.seed = s.seed;
  e.json_schema = !s.no_json_schema;
  e.max_cost_usd = s.max_cost;
  return e;
}

namespace {

// Material that names files without making them and finds without retrieving: enough
// for every template to be filled.
class StandInMaterials : public MaterialSource {
 public:
  explicit StandInMaterials(const Dataset& ds) : ds_(ds) {}
  fs::path overview_image(const Item& item) override {
    return "stand-in/" + item.id() + "/overview.png";
  }
  std::vector<fs::path> manual_pages(const Item& item) override {
    return {"stand-in/" + item.id() + "/page-0.png", "stand-in/" + item.id() + "/page-1.png"};
  }
  RetrievalHit find_manual(const Item& target) override { return {&target, 1, -1, "stand-in"}; }
  std::vector<RetrievalHit> similar_items(const Item& target, int k, RetrievalScope) override {
    std::vector<RetrievalHit> out;
    for (const Item& it : ds_.items())
      if (&it != &target && static_cast<int>(out.size()) < k)
        out.push_back({&it, 1, 0, "stand-in"});
    if (out.empty()) out.push_back({&target, 1, 0, "stand-in"});
    return out;
  }

 private:
  const Dataset& ds_;
};

}  // namespace

void check_prompt_templates(const Dataset& dataset, const std::vector<RunConfig>& configs,
                            const PromptSet& prompts, const Item& fixture,
                            const MaterialOptions& materials) {
  StandInMaterials stand_in(dataset);
  RequestBuilder builder(prompts, stand_in);
  bool clip_query = false;
  for (const RunConfig& c : configs) {
    if (!c.needs_endpoint()) continue;
    try {
      builder.build(c.method, fixture);
    } catch (const std::exception& e) {
      throw SetupError(
          fmt::format("{}: the prompt templates (--prompts) cannot be filled for {}: {}", c.id(),
                      fixture.id(), e.what()));
    }
    const MethodSpec* spec = find_method(c.method.method);
    clip_query |= spec && spec->uses_example_retrieval && materials.rag_query == "text";
  }
  if (clip_query) {
    try {
      ItemDocument doc;
      doc.id = fixture.id();
      doc.category = fixture.category;
      doc.name = fixture.name;
      fill_query_template(prompts.text("clip_query"), doc, "prompt template clip_query.txt");
    } catch (const std::exception& e) {
      throw SetupError(std::string("the CLIP text query (--prompts, --rag-query text): ") +
                       e.what());
    }
  }
}

}  // namespace rar
