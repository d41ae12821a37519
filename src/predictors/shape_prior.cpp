// The shape-prior predictor: logistic regression over part-pair shape features, trained
// leave-one-item-out. See docs/METRICS.md, "Shape-prior predictor".
#include "predictors/shape_prior.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/log.hpp"
#include "rar/metrics.hpp"
#include "rar/plugin.hpp"
#include "rar/predictors.hpp"
#include "rar/util.hpp"

namespace rar::shape_prior {
namespace {

double sigmoid(double z) {
  return z >= 0 ? 1 / (1 + std::exp(-z)) : std::exp(z) / (1 + std::exp(z));
}

// Solves H s = g for symmetric positive definite H (Cholesky, in place).
std::vector<double> solve_spd(std::vector<std::vector<double>> h, std::vector<double> g) {
  const std::size_t n = g.size();
  for (std::size_t j = 0; j < n; ++j) {
    double d = h[j][j];
    for (std::size_t k = 0; k < j; ++k) d -= h[j][k] * h[j][k];
    if (d <= 0) throw std::runtime_error("logistic regression: Hessian is not positive definite");
    h[j][j] = std::sqrt(d);
    for (std::size_t i = j + 1; i < n; ++i) {
      double s = h[i][j];
      for (std::size_t k = 0; k < j; ++k) s -= h[i][k] * h[j][k];
      h[i][j] = s / h[j][j];
    }
  }
  for (std::size_t i = 0; i < n; ++i) {  // L y = g
    for (std::size_t k = 0; k < i; ++k) g[i] -= h[i][k] * g[k];
    g[i] /= h[i][i];
  }
  for (std::size_t i = n; i-- > 0;) {  // L^T s = y
    for (std::size_t k = i + 1; k < n; ++k) g[i] -= h[k][i] * g[k];
    g[i] /= h[i][i];
  }
  return g;
}

}  // namespace

double LogisticModel::probability(const std::vector<double>& x) const {
  double z = bias;
  for (std::size_t k = 0; k < weights.size(); ++k) z += weights[k] * (x[k] - mean[k]) / scale[k];
  return sigmoid(z);
}

LogisticModel fit_logistic(const std::vector<std::vector<double>>& x, const std::vector<int>& y,
                           double l2) {
  if (x.empty() || x.size() != y.size())
    throw std::invalid_argument("fit_logistic: need as many labels as rows, and at least one");
  const std::size_t d = x[0].size();
  for (const auto& row : x)
    if (row.size() != d) throw std::invalid_argument("fit_logistic: rows differ in length");
  LogisticModel m;
  m.mean.assign(d, 0);
  m.scale.assign(d, 0);
  for (const auto& row : x)
    for (std::size_t k = 0; k < d; ++k) m.mean[k] += row[k] / x.size();
  for (const auto& row : x)
    for (std::size_t k = 0; k < d; ++k) m.scale[k] += (row[k] - m.mean[k]) * (row[k] - m.mean[k]);
  for (auto& s : m.scale) s = s > 0 ? std::sqrt(s / x.size()) : 1.0;  // constant: leave as is

  // Parameters theta = (weights..., bias); the bias is not penalized.
  std::vector<std::vector<double>> z(x.size(), std::vector<double>(d + 1, 1.0));
  for (std::size_t r = 0; r < x.size(); ++r)
    for (std::size_t k = 0; k < d; ++k) z[r][k] = (x[r][k] - m.mean[k]) / m.scale[k];
  std::vector<double> theta(d + 1, 0.0);
  for (m.iterations = 1; m.iterations <= 100; ++m.iterations) {
    std::vector<double> grad(d + 1, 0.0);
    std::vector<std::vector<double>> hess(d + 1, std::vector<double>(d + 1, 0.0));
    for (std::size_t r = 0; r < z.size(); ++r) {
      double s = 0;
      for (std::size_t k = 0; k <= d; ++k) s += theta[k] * z[r][k];
      const double p = sigmoid(s), w = p * (1 - p);
      for (std::size_t i = 0; i <= d; ++i) {
        grad[i] += (p - y[r]) * z[r][i];
        for (std::size_t j = 0; j <= i; ++j) hess[i][j] += w * z[r][i] * z[r][j];
      }
    }
    for (std::size_t i = 0; i <= d; ++i) {
      for (std::size_t j = 0; j < i; ++j) hess[j][i] = hess[i][j];
      if (i < d) {
        grad[i] += l2 * theta[i];
        hess[i][i] += l2;
      } else {
        hess[i][i] += 1e-9;  // keeps H definite when every label is the same
      }
    }
    const std::vector<double> step = solve_spd(hess, grad);
    double change = 0;
    for (std::size_t k = 0; k <= d; ++k) {
      theta[k] -= step[k];
      change = std::max(change, std::abs(step[k]));
    }
    if (change < 1e-10) break;
  }
  m.weights.assign(theta.begin(), theta.begin() + static_cast<long>(d));
  m.bias = theta[d];
  return m;
}

TrainedPrior train(const std::vector<TrainingItem>& training, double l2) {
  std::vector<std::vector<double>> x;
  std::vector<int> y;
  for (const TrainingItem& t : training)
    for (std::size_t k = 0; k < t.pairs->pairs.size(); ++k) {
      x.push_back(t.pairs->features[k]);
      const auto& truth = t.item->connections;
      y.push_back(std::binary_search(truth.begin(), truth.end(), t.pairs->pairs[k]) ? 1 : 0);
    }
  TrainedPrior prior;
  prior.model = fit_logistic(x, y, l2);

  // The threshold is the one with the best macro F1 over the training items, scored as the
  // benchmark scores (score_item); a grid of 0.01 is finer than the F1 curve varies.
  std::vector<std::vector<double>> probabilities;
  for (const TrainingItem& t : training) {
    std::vector<double> p;
    for (const auto& f : t.pairs->features) p.push_back(prior.model.probability(f));
    probabilities.push_back(std::move(p));
  }
  double best = -1;
  for (int step = 1; step < 100; ++step) {
    const double t = step / 100.0;
    double sum = 0;
    for (std::size_t i = 0; i < training.size(); ++i) {
      EdgeSet edges;
      const ItemPairs& ip = *training[i].pairs;
      for (std::size_t k = 0; k < ip.pairs.size(); ++k)
        if (probabilities[i][k] >= t) edges.push_back(ip.pairs[k]);
      sum += score_item(*training[i].item, edges).f1;
    }
    const double macro = sum / static_cast<double>(training.size());
    if (macro > best) {
      best = macro;
      prior.threshold = t;
    }
  }
  prior.training_f1 = best;
  return prior;
}

EdgeSet predict_pairs(const TrainedPrior& prior, const ItemPairs& target) {
  EdgeSet edges;
  for (std::size_t k = 0; k < target.pairs.size(); ++k)
    if (prior.model.probability(target.features[k]) >= prior.threshold)
      edges.push_back(target.pairs[k]);
  return edges;
}

namespace {

// The format of the cache file; the code that computed the features is in the key
// (RAR_SHAPES_CODE: a digest of shape_prior_features.cpp, shape_prior.hpp and the mesh loader,
// with the Bullet and assimp versions; src/predictors/CMakeLists.txt).
constexpr const char* kShapesFormat = "rar-shapes";
constexpr int kShapesVersion = 1;

std::vector<PartShape> cached_shapes(const Item& item, const ShapePriorOptions& options) {
  if (options.cache_dir.empty()) return describe_item(item, options.workers);
  std::string key_text = std::string(kShapesFormat) + " v" + std::to_string(kShapesVersion) +
                         "\ncode " + RAR_SHAPES_CODE + "\n";
  for (int p = 0; p < item.parts_ct; ++p) {
    const bool present =
        p < static_cast<int>(item.assets.meshes.size()) && !item.assets.meshes[p].empty() &&
        std::count(item.assets.missing_parts.begin(), item.assets.missing_parts.end(), p) == 0;
    key_text += present ? sha256_file(item.assets.meshes[p]) + "\n" : "missing\n";
  }
  const auto file = options.cache_dir / "shapes" / (sha256_hex(key_text) + ".json");
  std::error_code ec;
  if (std::filesystem::exists(file, ec)) {
    try {
      const auto j = nlohmann::json::parse(read_file(file));
      if (j.at("format") == kShapesFormat && j.at("version") == kShapesVersion &&
          j.at("parts").size() == static_cast<std::size_t>(item.parts_ct)) {
        std::vector<PartShape> parts;
        for (const auto& p : j.at("parts")) {
          PartShape s;
          s.present = p.at("present").get<bool>();
          s.extents = p.at("extents").get<std::array<double, 3>>();
          s.area = p.at("area").get<double>();
          s.volume = p.at("volume").get<double>();
          parts.push_back(s);
        }
        return parts;
      }
    } catch (const std::exception& e) {
      rar::log::warn("{}: ignoring unreadable shape cache {}: {}", item.id(), file.string(),
                     e.what());
    }
  }
  std::vector<PartShape> parts = describe_item(item, options.workers);
  nlohmann::json arr = nlohmann::json::array();
  for (const auto& s : parts)
    arr.push_back(
        {{"present", s.present}, {"extents", s.extents}, {"area", s.area}, {"volume", s.volume}});
  write_file_atomic(file, nlohmann::json{{"format", kShapesFormat},
                                         {"version", kShapesVersion},
                                         {"item", item.id()},
                                         {"parts", arr}}
                                  .dump() +
                              "\n");
  return parts;
}

class ShapePriorPredictor : public Predictor {
 public:
  explicit ShapePriorPredictor(ShapePriorOptions options) : options_(std::move(options)) {}
  std::string name() const override { return "shape-prior"; }

  EdgeSet predict(const Item& target, const Dataset& dataset) const override {
    // Training items: every other item of the corpus. The target contributes only its own
    // shapes (what its overview image shows), never its connections.
    std::vector<std::shared_ptr<const ItemPairs>> keep;
    std::vector<TrainingItem> training;
    for (const Item& item : dataset.items()) {
      if (item.id() == target.id()) continue;
      auto ip = pairs_of(item, /*is_target=*/false);
      if (!ip || ip->pairs.empty()) continue;
      training.push_back({&item, ip.get()});
      keep.push_back(std::move(ip));
    }
    if (training.empty())
      throw std::runtime_error("shape-prior: no training item besides " + target.id());
    const TrainedPrior prior = train(training, options_.l2);
    rar::log::debug("shape-prior {}: threshold {:.2f}, training macro F1 {:.3f}", target.id(),
                    prior.threshold, prior.training_f1);
    return predict_pairs(prior, *pairs_of(target, /*is_target=*/true));
  }

 private:
  // Features are computed once per item and object. The memo key includes the mesh paths,
  // so two datasets that share item names but not meshes never mix. nullptr: the item's
  // meshes could not be read (it is left out of training, with a warning).
  std::shared_ptr<const ItemPairs> pairs_of(const Item& item, bool is_target) const {
    std::string key = item.id();
    for (const auto& p : item.assets.meshes) key += "\n" + p.string();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = memo_.find(key);
      // A target whose meshes failed as a training item is retried so that its error shows.
      if (it != memo_.end() && (it->second || !is_target)) return it->second;
    }
    std::shared_ptr<const ItemPairs> pairs;
    try {
      pairs = std::make_shared<const ItemPairs>(item_pairs(item, cached_shapes(item, options_)));
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: no item can be described
    } catch (const std::exception& ex) {
      if (is_target) throw;
      rar::log::warn("shape-prior: leaving {} out of training: {}", item.id(), ex.what());
    }
    std::lock_guard<std::mutex> lock(mutex_);
    return memo_.insert_or_assign(key, pairs).first->second;
  }

  ShapePriorOptions options_;
  mutable std::mutex mutex_;
  mutable std::map<std::string, std::shared_ptr<const ItemPairs>> memo_;
};

}  // namespace
}  // namespace rar::shape_prior

namespace rar {

std::unique_ptr<Predictor> make_shape_prior_predictor(const ShapePriorOptions& options) {
  return std::make_unique<shape_prior::ShapePriorPredictor>(options);
}

}  // namespace rar
