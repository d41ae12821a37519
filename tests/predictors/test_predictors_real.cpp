// The mesh-based predictors end to end on the real IKEA-Manual data: the figures stated in
// docs/METRICS.md ("Geometric contact predictor", "Shape-prior predictor").
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <set>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"
#include "rar/predictors.hpp"
#include "support.hpp"

namespace rar {
namespace {

// Distances and features are cached here, keyed by mesh content (never stale), so that a
// rerun of the suite takes seconds instead of the first run's ~30 s of CPU.
const std::filesystem::path kWork = RAR_TEST_WORK_DIR;

// Regression snapshot: what `rar-eval predictors score --methods geometric,shape-prior`
// printed on the real data, as docs/METRICS.md states it; the tolerance only absorbs
// floating-point differences between builds. These figures have no closed form (they come
// from Bullet's surface distances between the meshes and a logistic regression trained on
// them), so they are pinned rather than derived: a change to the predictors, to Bullet or
// to the meshes shows here, and is then either a regression or a new figure that
// docs/METRICS.md and these constants take together. What the predictions do imply, the
// macro scores by the formulas of docs/METRICS.md, is checked beside them (plain_macro).
constexpr double kGeometricF1 = 0.878, kGeometricP = 0.880, kGeometricR = 0.888;
constexpr double kShapePriorF1 = 0.681, kShapePriorP = 0.615, kShapePriorR = 0.823;
constexpr double kGeometricMcc = 0.804, kShapePriorMcc = 0.363;
// Exact match is a share of the 102 items: 58.8 % is 60 items, 7.8 % is 8.
constexpr int kGeometricExactItems = 60, kShapePriorExactItems = 8;
constexpr double kTolerance = 0.005;

// Macro precision, recall, F1, exact match and MCC of the predictions by the formulas of
// docs/METRICS.md, computed here without the metrics library.
struct PlainMacro {
  double p = 0, r = 0, f1 = 0, exact = 0, mcc = 0;
};
PlainMacro plain_macro(const std::vector<const Item*>& items,
                       const std::map<std::string, Prediction>& predictions) {
  PlainMacro m;
  for (const Item* item : items) {
    const EdgeSet& pred = predictions.at(item->id()).edges;
    const std::set<Edge> truth(item->connections.begin(), item->connections.end());
    double tp = 0;
    for (const Edge& e : std::set<Edge>(pred.begin(), pred.end())) tp += truth.count(e);
    const double p = pred.empty() ? 0 : tp / pred.size();
    const double r = truth.empty() ? 0 : tp / truth.size();
    m.p += p;
    m.r += r;
    m.f1 += p + r > 0 ? 2 * p * r / (p + r) : 0;
    const std::set<Edge> predicted(pred.begin(), pred.end());
    m.exact += predicted == truth;
    // MCC over all n(n-1)/2 candidate pairs; 0 when a factor under the root is 0.
    const double pairs = item->parts_ct * (item->parts_ct - 1) / 2.0;
    const double fp = predicted.size() - tp, fn = truth.size() - tp, tn = pairs - tp - fp - fn;
    const double d = (tp + fp) * (tp + fn) * (tn + fp) * (tn + fn);
    m.mcc += d > 0 ? (tp * tn - fp * fn) / std::sqrt(d) : 0;
  }
  m.p /= items.size();
  m.r /= items.size();
  m.f1 /= items.size();
  m.exact /= items.size();
  m.mcc /= items.size();
  return m;
}

class RealData : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const auto dir = test::real_data_dir();
    if (dir.empty() || !std::filesystem::exists(dir / "main_data.json")) return;
    dataset_ = std::make_unique<Dataset>(Dataset::load(dir));
    ContactOptions c;
    c.cache_dir = kWork;
    for (const Item& item : dataset_->items()) {
      items_.push_back(&item);
      distances_.push_back(compute_pair_distances(item, c));
    }
  }
  static void TearDownTestSuite() {
    distances_.clear();
    items_.clear();
    dataset_.reset();
  }
  void SetUp() override {
    RAR_REQUIRE_REAL_DATA(dir);
    ASSERT_TRUE(dataset_);
    ASSERT_EQ(items_.size(), 102u);
  }
  static std::unique_ptr<Dataset> dataset_;
  static std::vector<const Item*> items_;
  static std::vector<PairDistances> distances_;
};
std::unique_ptr<Dataset> RealData::dataset_;
std::vector<const Item*> RealData::items_;
std::vector<PairDistances> RealData::distances_;

TEST_F(RealData, SweepIsMonotoneAndItsBestPointIsTheDefault) {
  const auto curve = sweep_thresholds(items_, distances_, geometric_sweep_fractions());
  std::size_t best = 0;
  for (std::size_t k = 0; k < curve.size(); ++k) {
    if (k > 0) {
      EXPECT_GE(curve[k].score.overall.recall, curve[k - 1].score.overall.recall);
      EXPECT_GE(curve[k].score.overall.tp, curve[k - 1].score.overall.tp);
      EXPECT_GE(curve[k].score.overall.fp, curve[k - 1].score.overall.fp);
    }
    if (curve[k].score.overall.f1 > curve[best].score.overall.f1) best = k;
  }
  // The threshold was chosen once, on all items, as the sweep's best macro F1.
  EXPECT_EQ(curve[best].fraction, kGeometricThreshold);
}

TEST_F(RealData, GeometricScoresAsDocumented) {
  const auto predictor = make_geometric_predictor(kGeometricThreshold, [] {
    ContactOptions c;
    c.cache_dir = kWork;
    return c;
  }());
  std::map<std::string, Prediction> predictions;
  for (const Item* item : items_)
    predictions[item->id()] = Prediction{item->id(), predictor->predict(*item, *dataset_)};
  const Scoreboard s = score_method("geometric", items_, predictions);
  EXPECT_NEAR(s.overall.f1, kGeometricF1, kTolerance);
  EXPECT_NEAR(s.overall.precision, kGeometricP, kTolerance);
  EXPECT_NEAR(s.overall.recall, kGeometricR, kTolerance);
  EXPECT_NEAR(s.overall.mcc, kGeometricMcc, kTolerance);
  EXPECT_NEAR(s.overall.exact * items_.size(), kGeometricExactItems, 1e-9);
  const PlainMacro m = plain_macro(items_, predictions);
  EXPECT_NEAR(s.overall.f1, m.f1, 1e-9);
  EXPECT_NEAR(s.overall.precision, m.p, 1e-9);
  EXPECT_NEAR(s.overall.recall, m.r, 1e-9);
  EXPECT_NEAR(s.overall.exact, m.exact, 1e-9);
  EXPECT_NEAR(s.overall.mcc, m.mcc, 1e-9);
}

TEST_F(RealData, PartsWithoutMeshesAreInNoContact) {
  int missing_parts = 0, missing_truth = 0;
  for (std::size_t k = 0; k < items_.size(); ++k) {
    const Item& item = *items_[k];
    EXPECT_EQ(distances_[k].missing_parts, item.assets.missing_parts) << item.id();
    missing_parts += static_cast<int>(item.assets.missing_parts.size());
    const EdgeSet e = contacts_within(distances_[k], ContactOptions{}.cap_fraction);
    for (int p : item.assets.missing_parts) {
      for (const Edge& pair : e) EXPECT_TRUE(pair.first != p && pair.second != p) << item.id();
      for (const Edge& pair : item.connections)
        missing_truth += (pair.first == p || pair.second == p) ? 1 : 0;
    }
  }
  // What the files imply: the part meshes absent from the parts dir, counted here.
  int absent = 0;
  for (const Item* item : items_)
    for (int i = 0; i < item->parts_ct; ++i) {
      char file[16];
      std::snprintf(file, sizeof file, "%02d.obj", i);
      absent += !std::filesystem::is_regular_file(dataset_->root() / "parts" / item->category /
                                                  item->name / file);
    }
  EXPECT_EQ(missing_parts, absent);
  EXPECT_EQ(missing_parts, 22);  // regression snapshot: the 22 of MISSING_PARTS.txt
  EXPECT_GT(missing_truth, 0);
}

TEST_F(RealData, ShapePriorScoresAsDocumented) {
  ShapePriorOptions o;
  o.cache_dir = kWork;
  const auto predictor = make_shape_prior_predictor(o);
  std::map<std::string, Prediction> predictions;
  for (const Item* item : items_)
    predictions[item->id()] = Prediction{item->id(), predictor->predict(*item, *dataset_)};
  const Scoreboard s = score_method("shape-prior", items_, predictions);
  EXPECT_NEAR(s.overall.f1, kShapePriorF1, kTolerance);
  EXPECT_NEAR(s.overall.precision, kShapePriorP, kTolerance);
  EXPECT_NEAR(s.overall.recall, kShapePriorR, kTolerance);
  EXPECT_NEAR(s.overall.mcc, kShapePriorMcc, kTolerance);
  EXPECT_NEAR(s.overall.exact * items_.size(), kShapePriorExactItems, 1e-9);
  const PlainMacro m = plain_macro(items_, predictions);
  EXPECT_NEAR(s.overall.f1, m.f1, 1e-9);
  EXPECT_NEAR(s.overall.precision, m.p, 1e-9);
  EXPECT_NEAR(s.overall.recall, m.r, 1e-9);
  EXPECT_NEAR(s.overall.exact, m.exact, 1e-9);
  EXPECT_NEAR(s.overall.mcc, m.mcc, 1e-9);
}

}  // namespace
}  // namespace rar
