#include "rar/predictors.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <map>
#include <stdexcept>

#include "rar/log.hpp"
#include "rar/plugin.hpp"

namespace rar {

EdgeSet complete_graph(int n) {
  EdgeSet e;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) e.emplace_back(i, j);
  return e;
}

EdgeSet chain_graph(int n) {
  EdgeSet e;
  for (int i = 0; i + 1 < n; ++i) e.emplace_back(i, i + 1);
  return e;
}

EdgeSet star_graph(int n) {
  EdgeSet e;
  for (int i = 1; i < n; ++i) e.emplace_back(0, i);
  return e;
}

namespace {

// A predictor that depends only on the part count.
class GraphPredictor : public Predictor {
 public:
  GraphPredictor(std::string name, EdgeSet (*graph)(int)) : name_(std::move(name)), graph_(graph) {}
  std::string name() const override { return name_; }
  EdgeSet predict(const Item& target, const Dataset&) const override {
    return graph_(target.parts_ct);
  }

 private:
  std::string name_;
  EdgeSet (*graph_)(int);
};

using Factory = std::function<std::unique_ptr<Predictor>(const PredictorOptions&)>;

const std::vector<std::pair<std::string, Factory>>& registry() {
  static const std::vector<std::pair<std::string, Factory>> r{
      {"complete",
       [](const PredictorOptions&) {
         return std::make_unique<GraphPredictor>("complete", complete_graph);
       }},
      {"chain",
       [](const PredictorOptions&) {
         return std::make_unique<GraphPredictor>("chain", chain_graph);
       }},
      {"star",
       [](const PredictorOptions&) {
         return std::make_unique<GraphPredictor>("star", star_graph);
       }},
      // Mesh-based (geometric.cpp, shape_prior.cpp).
      {"geometric",
       [](const PredictorOptions& o) {
         ContactOptions c;
         c.cache_dir = o.cache_dir;
         c.workers = o.workers;
         return make_geometric_predictor(kGeometricThreshold, c);
       }},
      {"shape-prior",
       [](const PredictorOptions& o) {
         ShapePriorOptions s;
         s.cache_dir = o.cache_dir;
         s.workers = o.workers;
         return make_shape_prior_predictor(s);
       }},
  };
  return r;
}

}  // namespace

const std::vector<std::string>& predictor_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& [name, f] : registry()) n.push_back(name);
    return n;
  }();
  return names;
}

bool is_predictor(const std::string& name) {
  const auto& n = predictor_names();
  return std::find(n.begin(), n.end(), name) != n.end();
}

std::unique_ptr<Predictor> make_predictor(const std::string& name,
                                          const PredictorOptions& options) {
  for (const auto& [n, f] : registry())
    if (n == name) return f(options);
  std::string valid;
  for (const auto& n : predictor_names()) valid += (valid.empty() ? "" : ", ") + n;
  throw std::invalid_argument("unknown predictor '" + name + "' (valid: " + valid + ")");
}

ItemPrediction predict_item(const Predictor& predictor, const Item& item, const Dataset& dataset) {
  try {
    return {predictor.predict(item, dataset), ""};
  } catch (const plugin::LoadError&) {
    throw;
  } catch (const std::exception& e) {
    const std::string why = e.what();
    return {{}, why.empty() ? "the predictor failed without a reason" : why};
  }
}

PredictorRun predict_items(const std::string& name, const std::vector<const Item*>& items,
                           const Dataset& dataset, const PredictorOptions& options) {
  auto predictor = make_predictor(name, options);
  PredictorRun out;
  for (const Item* item : items) {
    ItemPrediction p = predict_item(*predictor, *item, dataset);
    if (!p.ok()) {
      rar::log::warn("{}: {} skipped (scored as an empty prediction): {}", name, item->id(),
                     p.skipped);
      out.skipped[item->id()] = p.skipped;
    }
    out.predictions[item->id()] = Prediction{item->id(), std::move(p.edges)};
  }
  return out;
}

std::vector<Scoreboard> score_predictors(const std::vector<std::string>& names,
                                         const std::vector<const Item*>& items,
                                         const Dataset& dataset, const PredictorOptions& options) {
  for (const auto& name : names)
    if (!is_predictor(name)) make_predictor(name, options);  // throws, naming the valid ones
  std::vector<Scoreboard> boards;
  for (const auto& name : names) {
    const auto start = std::chrono::steady_clock::now();
    const PredictorRun run = predict_items(name, items, dataset, options);
    rar::log::info("{}: {} items in {:.1f} s{}", name, items.size(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(),
                   run.skipped.empty() ? "" : fmt::format(", {} skipped", run.skipped.size()));
    boards.push_back(score_method(name, items, run.predictions));
  }
  return boards;
}

}  // namespace rar
