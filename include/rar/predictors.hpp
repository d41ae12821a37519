// Offline predictors: connection sets computed without any model, used as floors and
// references beside the VLM methods. Chosen by name, like FAISS's index factory:
//   complete  every pair (recall 1)
//   chain     (i, i+1)
//   star      (0, i)
//   geometric    surfaces in contact in the assembled pose (privileged: a dataset reference)
//   shape-prior  logistic regression over the parts' own shapes, leave-one-item-out
#pragma once

#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"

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

// What the factory passes on to the predictors that need it.
struct PredictorOptions {
  std::filesystem::path cache_dir;  // mesh-based predictors cache their work here when set
  unsigned workers = 0;             // threads for mesh work (0 = hardware concurrency)
};

// Throws std::invalid_argument listing the valid names for an unknown one. A predictor
// object is thread-safe and remembers per-item work: keep one for all items of a run.
std::unique_ptr<Predictor> make_predictor(const std::string& name,
                                          const PredictorOptions& options = {});

// One item through `predictor` by the one error policy of every command (the runner,
// `score --floors`, `predictors score`, `report` and `view` floors): its edges, or, when the
// item cannot be predicted (an unreadable mesh), the reason it is skipped (this item only:
// scored as an empty prediction and counted as failed). plugin::LoadError (no mesh reader
// at all) propagates: every item would fail alike.
struct ItemPrediction {
  EdgeSet edges;
  std::string skipped;  // why the item was skipped; empty when predicted
  bool ok() const { return skipped.empty(); }
};
ItemPrediction predict_item(const Predictor& predictor, const Item& item, const Dataset& dataset);

// Every item's prediction by the predictor `name`, keyed by item id (a skipped item is an
// empty prediction, also listed with its reason in `skipped`, and warned about): the one
// loop of the floors. With options.cache_dir set (the work dir), the mesh-based predictors
// reuse what `run` and `predictors` computed there.
struct PredictorRun {
  std::map<std::string, Prediction> predictions;  // every item
  std::map<std::string, std::string> skipped;     // item id -> reason
};
PredictorRun predict_items(const std::string& name, const std::vector<const Item*>& items,
                           const Dataset& dataset, const PredictorOptions& options = {});

// The scoreboards of the predictors `names` (in that order) on `items`, each through
// predict_items, with the time each took logged. Throws std::invalid_argument naming an
// unknown predictor and the valid ones, before any work.
std::vector<Scoreboard> score_predictors(const std::vector<std::string>& names,
                                         const std::vector<const Item*>& items,
                                         const Dataset& dataset,
                                         const PredictorOptions& options = {});

// The trivial floors, usable directly.
EdgeSet complete_graph(int parts_ct);
EdgeSet chain_graph(int parts_ct);
EdgeSet star_graph(int parts_ct);

}  // namespace rar

// ---------------------------------------------------------------------------------------
// Mesh-based predictors (issue 7): "geometric" and "shape-prior". docs/METRICS.md has the
// method, the threshold sweep and what the two score on the real data.
// ---------------------------------------------------------------------------------------
namespace rar {

// Minimum distances between the surfaces of every pair of an item's parts, in the assembled
// pose the meshes are stored in. Exact (Bullet GJK on triangle pairs found by a Bullet AABB
// tree) up to `cap`; a pair farther apart than cap, or with a part whose mesh is missing,
// has distance +inf.
struct PairDistances {
  std::string item;
  int parts_ct = 0;
  double diagonal = 0;             // bounding-box diagonal of all present parts, mesh units
  double cap = 0;                  // mesh units; = cap_fraction * diagonal
  std::vector<int> missing_parts;  // no mesh: such a part is in no contact
  std::vector<double> distance;    // row-major parts_ct x parts_ct, symmetric, mesh units

  static constexpr double kFar = std::numeric_limits<double>::infinity();
  double at(int i, int j) const { return distance[static_cast<std::size_t>(i) * parts_ct + j]; }
  // The pair's distance as a fraction of the item diagonal (+inf when beyond the cap).
  double fraction(int i, int j) const { return at(i, j) / diagonal; }
};

struct ContactOptions {
  double cap_fraction = 0.05;       // distances are exact up to this fraction of the diagonal
  std::filesystem::path cache_dir;  // when set, results are cached here keyed by mesh hashes
  unsigned workers = 0;             // threads for the pair loop (0 = hardware concurrency)
};

// Loads the item's meshes and measures every pair. Throws std::runtime_error naming the
// item and the file when a mesh that exists cannot be read.
PairDistances compute_pair_distances(const Item& item, const ContactOptions& options = {});

// Every item's pair distances by the predictors' one error policy: an item whose meshes
// cannot be read is skipped with the reason (warned about, listed in `skipped`) and is in
// no contact (every pair kFar: scored as an empty prediction), so the other items still
// count. plugin::LoadError (no mesh reader) propagates. Logs the time and the cache used.
struct DistanceRun {
  std::vector<PairDistances> distances;        // one per item, in the order given
  std::map<std::string, std::string> skipped;  // item id -> reason
};
DistanceRun measure_items(const std::vector<const Item*>& items,
                          const ContactOptions& options = {});

// The pairs in contact at `fraction` of the item diagonal: distance <= fraction * diagonal.
// The sets are nested: a larger fraction never drops a pair.
EdgeSet contacts_within(const PairDistances& distances, double fraction);

// The thresholds (fractions of the item diagonal) the sweep reports, ascending; all are
// <= ContactOptions{}.cap_fraction.
const std::vector<double>& geometric_sweep_fractions();

// The geometric predictor's threshold: the sweep point with the best macro F1 on all 102
// items (`rar-eval predictors sweep`), chosen once. The predictor sees the assembled poses,
// which no VLM condition gets: it is a reference for the dataset, not a rival method.
inline constexpr double kGeometricThreshold = 0.001;

struct SweepPoint {
  double fraction = 0;
  Scoreboard score;
};

// Scores contacts_within(d, f) for every fraction f on the items `distances` covers (one
// entry per item, in the order of `items`).
std::vector<SweepPoint> sweep_thresholds(const std::vector<const Item*>& items,
                                         const std::vector<PairDistances>& distances,
                                         const std::vector<double>& fractions);

// A pair on which geometry and annotation disagree at a threshold: a ground-truth
// connection whose parts are farther apart than it (a hidden fastener, a missing mesh or
// an annotation error), or a pair within it that the annotation does not connect.
struct ContactDisagreement {
  Edge pair;
  bool in_truth = false;
  double fraction = 0;  // the pair's distance / item diagonal (+inf: beyond cap or missing)
};

// Far ground-truth pairs (farthest first), then close non-truth pairs (closest first).
std::vector<ContactDisagreement> contact_disagreements(const Item& item,
                                                       const PairDistances& distances,
                                                       double fraction);

// Swaps of two part ids in the annotation that raise the item's geometric F1 at `fraction`,
// found greedily (best swap first, at most `max_swaps`, each gaining >= min_gain): when a few
// swaps turn far ground-truth pairs into touching ones, part labels (or mesh files) are
// likely swapped. Parts without a mesh are never swapped.
struct LabelSwap {
  int a = -1, b = -1;
  double f1_before = 0, f1_after = 0;
};
std::vector<LabelSwap> label_swaps(const Item& item, const PairDistances& distances,
                                   double fraction, int max_swaps = 3, double min_gain = 0.05);

std::unique_ptr<Predictor> make_geometric_predictor(double fraction = kGeometricThreshold,
                                                    const ContactOptions& options = {});

struct ShapePriorOptions {
  double l2 = 1.0;                  // ridge penalty on the standardized weights
  std::filesystem::path cache_dir;  // when set, per-item shape features are cached here
  unsigned workers = 0;             // threads for loading meshes
};

// Logistic regression over part-pair shape features (never positions), trained on every
// item but the target; its probability threshold is the one with the best macro F1 on those
// training items.
std::unique_ptr<Predictor> make_shape_prior_predictor(const ShapePriorOptions& options = {});

}  // namespace rar
