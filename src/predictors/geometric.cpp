// The geometric contact predictor: pairs of parts whose surfaces, in the assembled pose the
// meshes are stored in, come within a fraction of the item's size. The geometry itself is in
// surface_distance.cpp (Bullet); this file loads meshes, caches and thresholds.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "predictors/surface_distance.hpp"
#include "rar/log.hpp"
#include "rar/mesh.hpp"
#include "rar/plugin.hpp"
#include "rar/predictors.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

// The cache file's format. What computed the distances is in the key: RAR_CONTACTS_CODE, a
// digest of this file, surface_distance.*, the mesh loader and the Bullet and assimp
// versions, made by src/predictors/CMakeLists.txt, so a changed algorithm never reads a stale
// cache and no version has to be bumped by hand.
constexpr const char* kContactsFormat = "rar-contacts";
constexpr int kContactsVersion = 1;
constexpr const char* kContactsCode = RAR_CONTACTS_CODE;

bool is_missing(const Item& item, int part) {
  return part >= static_cast<int>(item.assets.meshes.size()) || item.assets.meshes[part].empty() ||
         std::find(item.assets.missing_parts.begin(), item.assets.missing_parts.end(), part) !=
             item.assets.missing_parts.end();
}

// The cache key covers every input of the result: mesh contents, the cap, the format and the
// code that computed it.
std::string cache_key(const Item& item, double cap_fraction) {
  std::string text = std::string(kContactsFormat) + " v" + std::to_string(kContactsVersion) +
                     "\ncode " + kContactsCode + "\ncap_fraction " +
                     nlohmann::json(cap_fraction).dump() + "\n";
  for (int p = 0; p < item.parts_ct; ++p)
    text +=
        is_missing(item, p) ? std::string("missing\n") : sha256_file(item.assets.meshes[p]) + "\n";
  return sha256_hex(text);
}

nlohmann::json to_json(const PairDistances& d) {
  nlohmann::json pairs = nlohmann::json::array();
  for (int i = 0; i < d.parts_ct; ++i)
    for (int j = i + 1; j < d.parts_ct; ++j)
      if (std::isfinite(d.at(i, j))) pairs.push_back({i, j, d.at(i, j)});
  return {{"format", kContactsFormat},
          {"version", kContactsVersion},
          {"item", d.item},
          {"parts_ct", d.parts_ct},
          {"diagonal", d.diagonal},
          {"cap", d.cap},
          {"missing_parts", d.missing_parts},
          {"pairs", pairs}};
}

PairDistances from_json(const nlohmann::json& j) {
  if (j.at("format") != kContactsFormat || j.at("version") != kContactsVersion)
    throw std::runtime_error("not a rar-contacts v1 file");
  PairDistances d;
  d.item = j.at("item").get<std::string>();
  d.parts_ct = j.at("parts_ct").get<int>();
  d.diagonal = j.at("diagonal").get<double>();
  d.cap = j.at("cap").get<double>();
  d.missing_parts = j.at("missing_parts").get<std::vector<int>>();
  d.distance.assign(static_cast<std::size_t>(d.parts_ct) * d.parts_ct, PairDistances::kFar);
  for (const auto& p : j.at("pairs")) {
    const int a = p.at(0).get<int>(), b = p.at(1).get<int>();
    if (a < 0 || b < 0 || a >= d.parts_ct || b >= d.parts_ct)
      throw std::runtime_error("pair out of range");
    d.distance[a * d.parts_ct + b] = d.distance[b * d.parts_ct + a] = p.at(2).get<double>();
  }
  return d;
}

PairDistances measure(const Item& item, const ContactOptions& options) {
  const int n = item.parts_ct;
  PairDistances d;
  d.item = item.id();
  d.parts_ct = n;
  d.distance.assign(static_cast<std::size_t>(n) * n, PairDistances::kFar);

  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  std::vector<TriangleMesh> meshes(n);
  for (int p = 0; p < n; ++p)
    if (is_missing(item, p)) d.missing_parts.push_back(p);
  parallel_for(n, options.workers, [&](std::size_t p) {
    if (is_missing(item, static_cast<int>(p))) return;
    try {
      meshes[p] = load_mesh(item.assets.meshes[p]);
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: a setup problem, not this item's
    } catch (const std::exception& e) {
      throw std::runtime_error(item.id() + ": part " + std::to_string(p) + ": " + e.what());
    }
  });

  Bounds all;
  bool any = false;
  for (int p = 0; p < n; ++p) {
    if (is_missing(item, p)) continue;
    for (int k = 0; k < 3; ++k) {
      all.min[k] = any ? std::min(all.min[k], meshes[p].bounds.min[k]) : meshes[p].bounds.min[k];
      all.max[k] = any ? std::max(all.max[k], meshes[p].bounds.max[k]) : meshes[p].bounds.max[k];
    }
    any = true;
  }
  const Vec3 size = all.size();
  d.diagonal = std::sqrt(size[0] * size[0] + size[1] * size[1] + size[2] * size[2]);
  d.cap = options.cap_fraction * d.diagonal;
  if (!any) return d;

  const auto t1 = Clock::now();
  const Vec3 origin = all.center();
  std::vector<std::unique_ptr<geometry::SurfaceTree>> trees(n);
  parallel_for(n, options.workers, [&](std::size_t p) {
    if (is_missing(item, static_cast<int>(p))) return;
    trees[p] = std::make_unique<geometry::SurfaceTree>(meshes[p], origin);
    meshes[p] = TriangleMesh{};  // the tree holds its own copy; free memory early
  });

  const auto t2 = Clock::now();
  std::vector<Edge> pairs;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j)
      if (trees[i] && trees[j]) pairs.emplace_back(i, j);
  std::atomic<long> triangle_pairs{0}, gjk_failures{0};
  parallel_for(pairs.size(), options.workers, [&](std::size_t k) {
    const auto [i, j] = pairs[k];
    geometry::DistanceStats& stats = geometry::thread_distance_stats();
    const geometry::DistanceStats before = stats;
    const double dist = geometry::surface_distance(*trees[i], *trees[j], d.cap);
    d.distance[i * n + j] = d.distance[j * n + i] = dist;
    triangle_pairs += stats.triangle_pairs - before.triangle_pairs;
    gjk_failures += stats.gjk_failures - before.gjk_failures;
  });
  const auto ms = [](auto a, auto b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
  };
  rar::log::debug(
      "{}: {} part pairs, {} triangle pairs measured, {} GJK non-convergences; load {:.0f} ms, "
      "trees {:.0f} ms, distances {:.0f} ms",
      item.id(), pairs.size(), triangle_pairs.load(), gjk_failures.load(), ms(t0, t1), ms(t1, t2),
      ms(t2, Clock::now()));
  return d;
}

}  // namespace

PairDistances compute_pair_distances(const Item& item, const ContactOptions& options) {
  if (options.cache_dir.empty()) return measure(item, options);
  const std::filesystem::path file =
      options.cache_dir / "contacts" / (cache_key(item, options.cap_fraction) + ".json");
  std::error_code ec;
  if (std::filesystem::exists(file, ec)) {
    try {
      PairDistances d = from_json(nlohmann::json::parse(read_file(file)));
      if (d.parts_ct == item.parts_ct) {
        d.item = item.id();  // the same meshes may serve an item under another name
        return d;
      }
    } catch (const std::exception& e) {
      rar::log::warn("{}: ignoring unreadable contact cache {}: {}", item.id(), file.string(),
                     e.what());
    }
  }
  PairDistances d = measure(item, options);
  write_file_atomic(file, to_json(d).dump() + "\n");
  return d;
}

DistanceRun measure_items(const std::vector<const Item*>& items, const ContactOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  DistanceRun out;
  for (std::size_t k = 0; k < items.size(); ++k) {
    const Item& item = *items[k];
    try {
      out.distances.push_back(compute_pair_distances(item, options));
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: every item would fail alike
    } catch (const std::exception& e) {
      rar::log::warn("{} skipped (in no contact: scored as an empty prediction): {}", item.id(),
                     e.what());
      out.skipped[item.id()] = e.what();
      PairDistances none;
      none.item = item.id();
      none.parts_ct = item.parts_ct;
      none.distance.assign(static_cast<std::size_t>(item.parts_ct) * item.parts_ct,
                           PairDistances::kFar);
      out.distances.push_back(std::move(none));
    }
    rar::log::debug("[{}/{}] {}", k + 1, items.size(), item.id());
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  rar::log::info("pair distances of {} items in {:.1f} s ({}){}", items.size(), secs,
                 options.cache_dir.empty() ? "no cache" : "cache " + options.cache_dir.string(),
                 out.skipped.empty() ? "" : ", " + std::to_string(out.skipped.size()) + " skipped");
  return out;
}

EdgeSet contacts_within(const PairDistances& d, double fraction) {
  EdgeSet edges;
  const double limit = fraction * d.diagonal;
  for (int i = 0; i < d.parts_ct; ++i)
    for (int j = i + 1; j < d.parts_ct; ++j)
      if (d.at(i, j) <= limit) edges.emplace_back(i, j);
  return edges;
}

const std::vector<double>& geometric_sweep_fractions() {
  static const std::vector<double> fractions{0,      0.00025, 0.0005, 0.00075, 0.001,
                                             0.0015, 0.002,   0.003,  0.005,   0.0075,
                                             0.01,   0.015,   0.02,   0.03,    0.05};
  return fractions;
}

std::vector<SweepPoint> sweep_thresholds(const std::vector<const Item*>& items,
                                         const std::vector<PairDistances>& distances,
                                         const std::vector<double>& fractions) {
  if (items.size() != distances.size())
    throw std::invalid_argument("sweep_thresholds: one PairDistances per item is needed");
  std::vector<SweepPoint> curve;
  for (double f : fractions) {
    std::map<std::string, Prediction> predictions;
    for (std::size_t k = 0; k < items.size(); ++k) {
      Prediction p;
      p.item = items[k]->id();
      p.edges = contacts_within(distances[k], f);
      predictions.emplace(p.item, std::move(p));
    }
    curve.push_back({f, score_method("geometric", items, predictions)});
  }
  return curve;
}

std::vector<ContactDisagreement> contact_disagreements(const Item& item, const PairDistances& d,
                                                       double fraction) {
  std::vector<ContactDisagreement> far_truth, close_other;
  const EdgeSet predicted = contacts_within(d, fraction);
  for (const Edge& e : item.connections)
    if (!std::binary_search(predicted.begin(), predicted.end(), e))
      far_truth.push_back({e, true, d.fraction(e.first, e.second)});
  for (const Edge& e : predicted)
    if (!std::binary_search(item.connections.begin(), item.connections.end(), e))
      close_other.push_back({e, false, d.fraction(e.first, e.second)});
  std::stable_sort(far_truth.begin(), far_truth.end(),
                   [](const auto& x, const auto& y) { return x.fraction > y.fraction; });
  std::stable_sort(close_other.begin(), close_other.end(),
                   [](const auto& x, const auto& y) { return x.fraction < y.fraction; });
  far_truth.insert(far_truth.end(), close_other.begin(), close_other.end());
  return far_truth;
}

namespace {

double f1_of(const EdgeSet& predicted, const EdgeSet& truth) {
  std::size_t tp = 0;
  for (const Edge& e : predicted) tp += std::binary_search(truth.begin(), truth.end(), e);
  if (tp == 0) return 0;
  const double p = double(tp) / predicted.size(), r = double(tp) / truth.size();
  return 2 * p * r / (p + r);
}

EdgeSet swap_labels(const EdgeSet& edges, int a, int b) {
  auto relabel = [&](int p) { return p == a ? b : p == b ? a : p; };
  EdgeSet out;
  for (const Edge& e : edges) out.push_back(make_edge(relabel(e.first), relabel(e.second)));
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

std::vector<LabelSwap> label_swaps(const Item& item, const PairDistances& d, double fraction,
                                   int max_swaps, double min_gain) {
  const EdgeSet predicted = contacts_within(d, fraction);
  EdgeSet truth = item.connections;
  std::vector<LabelSwap> swaps;
  for (int round = 0; round < max_swaps; ++round) {
    LabelSwap best;
    best.f1_before = best.f1_after = f1_of(predicted, truth);
    // A part without a mesh touches nothing, so moving its label proves nothing.
    auto meshless = [&](int p) {
      return std::count(d.missing_parts.begin(), d.missing_parts.end(), p) > 0;
    };
    for (int a = 0; a < item.parts_ct; ++a)
      for (int b = a + 1; b < item.parts_ct; ++b) {
        if (meshless(a) || meshless(b)) continue;
        const double f1 = f1_of(predicted, swap_labels(truth, a, b));
        if (f1 > best.f1_after) best.a = a, best.b = b, best.f1_after = f1;
      }
    if (best.a < 0 || best.f1_after - best.f1_before < min_gain) break;
    truth = swap_labels(truth, best.a, best.b);
    swaps.push_back(best);
  }
  return swaps;
}

namespace {

// Measures each item once per predictor object: the runner calls predict() per item, and a
// report may ask for the same item again.
class GeometricPredictor : public Predictor {
 public:
  GeometricPredictor(double fraction, ContactOptions options)
      : fraction_(fraction), options_(std::move(options)) {}
  std::string name() const override { return "geometric"; }
  EdgeSet predict(const Item& target, const Dataset&) const override {
    return contacts_within(distances(target), fraction_);
  }

 private:
  const PairDistances& distances(const Item& item) const {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = memo_.find(item.id());
      if (it != memo_.end()) return it->second;
    }
    PairDistances d = compute_pair_distances(item, options_);
    std::lock_guard<std::mutex> lock(mutex_);
    return memo_.emplace(item.id(), std::move(d)).first->second;
  }

  double fraction_;
  ContactOptions options_;
  mutable std::mutex mutex_;
  mutable std::map<std::string, PairDistances> memo_;
};

}  // namespace

std::unique_ptr<Predictor> make_geometric_predictor(double fraction,
                                                    const ContactOptions& options) {
  if (!(fraction >= 0) || fraction > options.cap_fraction)
    throw std::invalid_argument(
        "geometric threshold " + std::to_string(fraction) +
        " must lie in [0, cap_fraction = " + std::to_string(options.cap_fraction) + "]");
  return std::make_unique<GeometricPredictor>(fraction, options);
}

}  // namespace rar
