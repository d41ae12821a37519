// Offline predictors: connection sets computed without any model, used as floors and
// references beside the VLM methods. Chosen by name, like FAISS's index factory:
//   complete  every pair (recall 1)
//   chain     (i, i+1)
//   star      (0, i)
// (issue 7 adds geometric and shape-prior here.)
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "rar/dataset.hpp"

namespace rar {

class Predictor {
 public:
  virtual ~Predictor() = default;
  virtual std::string name() const = 0;
  // Predicts the connections of `target`. `dataset` is the whole corpus, for predictors
  // that learn from the other items; a predictor must never read the target's truth.
  virtual EdgeSet predict(const Item& target, const Dataset& dataset) const = 0;
};

// The names make_predictor accepts, in report order.
const std::vector<std::string>& predictor_names();
bool is_predictor(const std::string& name);

// Throws std::invalid_argument listing the valid names for an unknown one.
std::unique_ptr<Predictor> make_predictor(const std::string& name);

// The trivial floors, usable directly.
EdgeSet complete_graph(int parts_ct);
EdgeSet chain_graph(int parts_ct);
EdgeSet star_graph(int parts_ct);

}  // namespace rar
