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

// A line for (config, item) with the item's fields, as every solver starts it.
ResultLine new_line(const std::string& config, const std::string& method, const Item& item) {
  ResultLine line;
  line.config = config;
  line.method = method;
  line.item = item.id();
  line.category = item.category;
  line.parts_ct = item.parts_ct;
  return line;
}

std::vector<std::pair<long, long>> entries_of(const EdgeSet& edges) {
  return {edges.begin(), edges.end()};
}

// Every line ends the same way: its status and why, the prediction and its metrics (as
// scored_prediction scores it, so the stored figures are what every reader computes).
ResultLine finish(ResultLine line, const Item& item, Status status, const std::string& reason,
                  const EdgeSet& edges) {
  line.status = status;
  line.reason = reason;
  line.entries = entries_of(edges);
  // A tree line's metrics are the tree table's (rar/tree.hpp), computed by every reader.
  if (!line.is_tree()) line.score = score_item(item, scored_prediction(line, item).edges);
  return line;
}

// What the retriever said of each retrieved item: its score (higher is better), its
// distance (none for a retriever without one, BM25) and which retriever it was. A number
// that is not finite is recorded as none (JSON has no NaN).
std::vector<RecordedHit> hits_record(const std::vector<RetrievalHit>& hits) {
  std::vector<RecordedHit> out;
  for (const RetrievalHit& h : hits) {
    RecordedHit r;
    r.item = h.item ? h.item->id() : "";
    if (std::isfinite(h.score)) r.score = h.score;
    if (std::isfinite(h.distance) && h.distance >= 0) r.distance = h.distance;
    r.retriever = h.retriever;
    out.push_back(std::move(r));
  }
  return out;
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
  std::optional<ResultLine> solve(const Item& item) const override {
    ResultLine line = new_line(name_, name_, item);
    line.offline = true;
    // No mesh reader at all throws (stops the run, writes no line); an unreadable mesh
    // skips this item only.
    ItemPrediction p = predict_item(*predictor_, item, dataset_);
    if (!p.ok()) return finish(std::move(line), item, Status::kSkipped, p.skipped, {});
    return finish(std::move(line), item, Status::kOk, "", p.edges);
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
        task_(*find_task(config_.task)),
        client_(context.client),
        materials_(context.materials),
        prompts_(context.prompts) {}
  std::string id() const override { return config_.id(); }

  std::optional<ResultLine> solve(const Item& item) const override { return solve_sample(item, 0); }
  bool sampled() const override { return true; }
  std::optional<ResultLine> solve_sample(const Item& item, int sample) const override {
    std::optional<ResultLine> line = ask(item, sample);
    // The key never reaches a results line: a server may repeat it in an answer or an
    // error, and a local error may quote a request. Every string the line holds is checked.
    if (line && client_) redact_strings(*line, *client_);
    return line;
  }

 private:
  static void redact_strings(ResultLine& line, const VlmClient& client) {
    auto redact = [&](std::string& text) { text = client.redact(text); };
    redact(line.reason);
    if (line.request)
      for (PromptMessage& m : line.request->prompt)
        for (PromptPart& p : m.parts) redact(p.text);
    if (line.answer) {
      AnswerRecord& a = *line.answer;
      for (std::string* t : {&a.served_model, &a.system_fingerprint, &a.finish_reason}) redact(*t);
      if (a.raw_text) redact(*a.raw_text);
    }
  }

  std::optional<ResultLine> ask(const Item& item, int sample) const {
    ResultLine line = new_line(config_.id(), config_.method, item);
    line.sample = sample;
    line.task = task_.name;
    if (spec_.takes_k) line.k = config_.k;
    if (spec_.takes_scope) line.retrieval = to_string(config_.scope);
    if (!client_ || !materials_ || !prompts_)
      return finish(std::move(line), item, Status::kSetupError, "no VLM endpoint configured", {});
    BuiltRequest built;
    try {
      built = RequestBuilder(*prompts_, *materials_).build(config_, item);
    } catch (const MissingMaterial& e) {  // the item lacks it: asking again will not help
      return finish(std::move(line), item, Status::kSkipped, e.what(), {});
    } catch (const plugin::LoadError&) {  // no page or overview renderer: stops the run
      throw;
    } catch (const std::exception& e) {
      return finish(std::move(line), item, Status::kSetupError, e.what(), {});
    }
    built.request.sample = sample;
    line.request = RequestRecord{built.images, built.retrieved, hits_record(built.hits), true,
                                 prompt_record(built.request)};
    Asked asked;
    try {
      asked = ask_model(*client_, built.request);
    } catch (const std::exception& e) {  // an image that cannot be read or encoded
      return finish(std::move(line), item, Status::kSetupError, e.what(), {});
    }
    const ChatResult& r = asked.result;
    if (r.deferred) return std::nullopt;  // batch mode: asked by the next batch, no line yet
    if (!r.ok && (client_->cancelled() || r.cost_capped)) return std::nullopt;  // not asked
    AnswerRecord& answer = line.answer.emplace(std::move(asked.answer));
    if (!r.ok) return finish(std::move(line), item, Status::kApiError, r.error, {});
    // The task's parser: the connection list or the tree, with the same fallbacks.
    TaskAnswer p = task_.parse(r.text, item);
    answer.parse_strategy = p.ok() ? p.strategy : "none";
    if (!line.is_tree()) answer.dropped = p.dropped;
    // A cut answer is not final: asking again (more tokens, another sample) can complete
    // it. What it holds is scored meanwhile. One whose document happens to be complete is
    // ok.
    if (r.truncated() && (!p.ok() || p.partial)) {
      answer.partial = p.partial;
      // A reasoning model that thought until the budget ran out answers nothing: not a
      // parse error, and the reason says where the tokens went.
      if (r.usage.reasoning_tokens > 0 && r.text.find_first_not_of(" \t\r\n") == std::string::npos)
        return finish(std::move(line), item, Status::kTruncated,
                      fmt::format("the answer was cut at --max-tokens {} (finish_reason length) "
                                  "before any text: the budget went to reasoning ({} reasoning "
                                  "tokens of {}); raise --max-tokens or lower --reasoning-effort",
                                  client_->options().max_tokens, r.usage.reasoning_tokens,
                                  r.usage.completion_tokens),
                      {});
      const std::string what = line.is_tree() ? "parts of the tree" : "complete entries";
      return finish_task(
          std::move(line), item, Status::kTruncated,
          fmt::format("the answer was cut at --max-tokens {} (finish_reason "
                      "length); {}",
                      client_->options().max_tokens,
                      p.partial ? fmt::format("scored on the {} {} before the cut", p.count, what)
                                : "nothing before the cut could be read"),
          p);
    }
    if (!p.ok()) return finish(std::move(line), item, Status::kParseError, p.error, {});
    return finish_task(std::move(line), item, Status::kOk, "", p);
  }

  // The line of a parsed answer: its entries, or its tree and what validation found in it
  // (recorded as given; the reason names the problems).
  static ResultLine finish_task(ResultLine line, const Item& item, Status status,
                                std::string reason, const TaskAnswer& p) {
    if (!line.is_tree())
      return finish(std::move(line), item, status, reason, {p.entries.begin(), p.entries.end()});
    line.tree = p.tree;
    line.tree_check = p.tree_check;
    if (p.tree_check && !p.tree_check->valid())
      reason += (reason.empty() ? "" : "; ") + fmt::format("invalid tree: {}", p.problems);
    return finish(std::move(line), item, status, reason, {});
  }

  MethodConfig config_;
  const MethodSpec& spec_;
  const TaskSpec& task_;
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
