// The two kinds of solver: a method of the registry against the VLM endpoint, and an
// offline predictor.
#include <fmt/format.h>

#include <cmath>
#include <stdexcept>

#include "rar/parse.hpp"
#include "rar/plugin.hpp"
#include "rar/predictors.hpp"
#include "rar/runner.hpp"

namespace rar {
namespace {

using json = nlohmann::json;

json edges_json(const EdgeSet& edges) {
  json out = json::array();
  for (const Edge& e : edges) out.push_back({e.first, e.second});
  return out;
}

// The counts and every metric of the metric table (rar/metrics.hpp).
json metrics_json(const ItemScore& s) {
  json j = item_metrics_json(s);
  j.update({{"tp", s.tp}, {"fp", s.fp}, {"fn", s.fn}});
  return j;
}

// Every line ends the same way: its status and why, the edges scored and their metrics.
void finish(json& line, const Item& item, const std::string& status, const std::string& reason,
            const EdgeSet& edges) {
  line["status"] = status;
  line["reason"] = reason;
  line["edges"] = edges_json(edges);
  line["metrics"] = metrics_json(score_item(item, edges));
}

// The messages as sent, for `rar-eval view`: text as it is and each image as its absolute
// path (the file the client encoded), in order, so the prompt can be shown with the
// images where they were.
json prompt_json(const ChatRequest& request) {
  json out = json::array();
  for (const Message& m : request.messages) {
    json parts = json::array();
    for (const ContentPart& p : m.content)
      parts.push_back(p.is_image() ? json{{"image", std::filesystem::absolute(p.image).string()}}
                                   : json{{"text", p.text}});
    out.push_back({{"role", m.role}, {"content", std::move(parts)}});
  }
  return out;
}

// What the retriever said of each retrieved item: its score (higher is better), its
// distance (null for a retriever without one, BM25) and which retriever it was.
// A number that is not finite is written as null (JSON has no NaN; the reader takes null).
json hits_json(const std::vector<RetrievalHit>& hits) {
  json out = json::array();
  for (const RetrievalHit& h : hits)
    out.push_back(
        {{"item", h.item ? json(h.item->id()) : json()},
         {"score", std::isfinite(h.score) ? json(h.score) : json()},
         {"distance", std::isfinite(h.distance) && h.distance >= 0 ? json(h.distance) : json()},
         {"retriever", h.retriever}});
  return out;
}

// The request settings a results line records, as the client sent them.
json params_json(const EndpointOptions& o) {
  return {{"temperature", o.temperature},
          {"max_tokens", o.max_tokens},
          {"top_p", o.top_p},
          {"seed", o.seed ? json(*o.seed) : json()},
          {"json_schema", o.json_schema},
          {"stream", o.stream}};
}

class PredictorSolver final : public Solver {
 public:
  PredictorSolver(std::string name, const SolverContext& context)
      : name_(std::move(name)), dataset_(context.dataset) {
    PredictorOptions options;
    options.cache_dir = context.work_dir;  // the same cache as `rar-eval predictors`
    predictor_ = make_predictor(name_, options);
  }
  std::string id() const override { return name_; }
  void solve(const Item& item, json& line) const override {
    line["method"] = name_;
    line["offline"] = true;
    try {
      finish(line, item, "ok", "", predictor_->predict(item, dataset_));
    } catch (const plugin::LoadError&) {  // no mesh reader at all: stops the run, writes no line
      throw;
    } catch (const std::exception& e) {  // an unreadable mesh: this item only
      finish(line, item, "skipped", e.what(), {});
    }
  }

 private:
  std::string name_;
  const Dataset& dataset_;
  std::unique_ptr<Predictor> predictor_;
};

class MethodSolver final : public Solver {
 public:
  MethodSolver(MethodConfig config, const SolverContext& context)
      : config_(std::move(config)),
        spec_(*find_method(config_.method)),
        client_(context.client),
        materials_(context.materials),
        prompts_(context.prompts) {}
  std::string id() const override { return config_.id(); }

  void solve(const Item& item, json& line) const override {
    ask(item, line);
    // The key never reaches a results line: a server may repeat it in an answer or an
    // error, and a local error may quote a request. Every string the line holds is checked.
    if (client_) redact_strings(line, *client_);
  }

 private:
  static void redact_strings(json& j, const VlmClient& client) {
    if (j.is_string()) {
      std::string redacted = client.redact(j.get_ref<const std::string&>());
      if (redacted != j.get_ref<const std::string&>()) j = std::move(redacted);
    } else if (j.is_structured()) {
      for (json& v : j) redact_strings(v, client);
    }
  }

  void ask(const Item& item, json& line) const {
    line["method"] = config_.method;
    if (spec_.takes_k) line["k"] = config_.k;
    if (spec_.takes_scope) line["retrieval"] = to_string(config_.scope);
    if (!client_ || !materials_ || !prompts_)
      return finish(line, item, "setup_error", "no VLM endpoint configured", {});
    BuiltRequest built;
    try {
      built = RequestBuilder(*prompts_, *materials_).build(config_, item);
    } catch (const MissingMaterial& e) {  // the item lacks it: asking again will not help
      return finish(line, item, "skipped", e.what(), {});
    } catch (const plugin::LoadError&) {  // no page or overview renderer: stops the run
      throw;
    } catch (const std::exception& e) {
      return finish(line, item, "setup_error", e.what(), {});
    }
    line["images"] = built.images;
    line["retrieved"] = built.retrieved;
    line["retrieval_hits"] = hits_json(built.hits);
    line["prompt"] = prompt_json(built.request);
    ChatResult r;
    try {
      r = client_->complete(built.request);
    } catch (const std::exception& e) {  // an image that cannot be read or encoded
      return finish(line, item, "setup_error", e.what(), {});
    }
    if (!r.ok && client_->cancelled()) {
      line["status"] = "cancelled";
      return;
    }
    record_answer(r, line);
    if (!r.ok) {
      line["http_status"] = r.http_status;
      return finish(line, item, "api_error", r.error, {});
    }
    ParseResult p = parse_connections(r.text, item.id(), item.parts_ct);
    line["parse_strategy"] = to_string(p.strategy);
    line["dropped"] = {{"out_of_range", p.prediction.out_of_range},
                       {"self_loops", p.prediction.self_loops},
                       {"duplicates", p.prediction.duplicates},
                       {"malformed", p.malformed_entries}};
    // A cut answer is not final: asking again (more tokens, another sample) can complete
    // it. What it holds is scored meanwhile. One whose document happens to be complete is
    // ok.
    if (r.truncated() && (!p.ok() || p.partial())) {
      line["partial"] = p.partial();
      return finish(line, item, "truncated",
                    fmt::format("the answer was cut at --max-tokens {} (finish_reason length); {}",
                                client_->options().max_tokens,
                                p.partial() ? fmt::format("scored on the {} complete entries "
                                                          "before the cut",
                                                          p.prediction.edges.size())
                                            : "nothing before the cut could be read"),
                    p.prediction.edges);
    }
    if (!p.ok()) return finish(line, item, "parse_error", p.error, {});
    finish(line, item, "ok", "", p.prediction.edges);
  }

  // What the client says of the answer (or the failure): model, tokens, cost, time.
  void record_answer(const ChatResult& r, json& line) const {
    const EndpointOptions& o = client_->options();
    line["model"] = o.model;
    line["served_model"] = r.served_model;
    if (!r.system_fingerprint.empty()) line["system_fingerprint"] = r.system_fingerprint;
    line["request_hash"] = r.request_hash;
    line["params"] = params_json(o);
    line["usage"] = {{"prompt_tokens", r.usage.prompt_tokens},
                     {"cached_prompt_tokens", r.usage.cached_prompt_tokens},
                     {"completion_tokens", r.usage.completion_tokens}};
    line["cost_usd"] = r.cost_known ? json(r.cost_usd) : json();
    line["latency_s"] = r.latency_s;
    line["elapsed_s"] = r.elapsed_s;
    line["cached"] = r.cached;
    line["attempts"] = r.attempts;
    line["finish_reason"] = r.finish_reason;
    if (r.ok) line["raw_text"] = r.text;
  }

  MethodConfig config_;
  const MethodSpec& spec_;
  VlmClient* client_;
  MaterialSource* materials_;
  const PromptSet* prompts_;
};

}  // namespace

std::unique_ptr<Solver> make_solver(const RunConfig& config, const SolverContext& context) {
  if (config.needs_endpoint()) return std::make_unique<MethodSolver>(config.method, context);
  if (is_predictor(config.method.method))
    return std::make_unique<PredictorSolver>(config.method.method, context);
  throw std::invalid_argument("unknown method or predictor '" + config.method.method + "'");
}

}  // namespace rar
