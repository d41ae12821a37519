// The shape-prior predictor's parts (private to the predictors stage; tests include it).
//
// It knows what a parts-overview image shows: each part's own shape, seen in its own frame.
// It never uses where a part stands in the assembly: extents are taken along the part's
// principal axes, so the same part placed anywhere, turned any way, gets the same features.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/mesh.hpp"

namespace rar::shape_prior {

struct PartShape {
  bool present = false;             // false: the part has no mesh
  std::array<double, 3> extents{};  // principal-axis box, longest first, metres
  double area = 0;                  // surface area, m^2
  double volume = 0;                // enclosed volume, m^3 (approximate for open meshes)
};

// Position- and orientation-free description of one mesh.
PartShape describe_part(const TriangleMesh& mesh);

// Every part of an item (missing meshes give present = false). Throws std::runtime_error
// naming the item and file when a mesh that exists cannot be read.
std::vector<PartShape> describe_item(const Item& item, unsigned workers);

// Whether two parts look the same: extents and area within 3 %.
bool same_shape(const PartShape& a, const PartShape& b);

// The features of the pair (a, b) of an item's parts, symmetric in a and b. Both parts must
// be present.
std::vector<double> pair_features(const std::vector<PartShape>& parts, int a, int b);
const std::vector<std::string>& feature_names();

// L2-regularized logistic regression fitted by Newton's method on standardized features.
struct LogisticModel {
  std::vector<double> mean, scale;  // standardization, from the training rows
  std::vector<double> weights;      // on standardized features
  double bias = 0;
  int iterations = 0;
  double probability(const std::vector<double>& x) const;
};

// Rows x with labels y in {0, 1}. Throws std::invalid_argument on empty or ragged input.
LogisticModel fit_logistic(const std::vector<std::vector<double>>& x, const std::vector<int>& y,
                           double l2);

// One item's candidate pairs (both parts present) and their features.
struct ItemPairs {
  std::vector<Edge> pairs;
  std::vector<std::vector<double>> features;
};
ItemPairs item_pairs(const Item& item, const std::vector<PartShape>& parts);

// A training item: its pairs' features and the item whose truth labels them.
struct TrainingItem {
  const Item* item = nullptr;
  const ItemPairs* pairs = nullptr;
};

// A model and the probability threshold with the best macro F1 on its own training items.
struct TrainedPrior {
  LogisticModel model;
  double threshold = 0.5;
  double training_f1 = 0;
};
TrainedPrior train(const std::vector<TrainingItem>& training, double l2);

// The pairs of `target` the trained prior predicts (probability >= threshold).
EdgeSet predict_pairs(const TrainedPrior& prior, const ItemPairs& target);

}  // namespace rar::shape_prior
