// The mesh-based predictors end to end on the real IKEA-Manual data: the figures stated in
// docs/METRICS.md ("Geometric contact predictor", "Shape-prior predictor").
#include <gtest/gtest.h>

#include <algorithm>
#include <memory>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"
#include "rar/predictors.hpp"
#include "support.hpp"

namespace rar {
namespace {

// Distances and features are cached here, keyed by mesh content (never stale), so that a
// rerun of the suite takes seconds instead of the first run's ~30 s of CPU.
const std::filesystem::path kWork = RAR_TEST_WORK_DIR;

// What `rar-eval predictors score --methods geometric,shape-prior` printed on the real data
// (docs/METRICS.md); the tolerance only absorbs floating-point differences between builds.
constexpr double kGeometricF1 = 0.878, kGeometricP = 0.880, kGeometricR = 0.888;
constexpr double kShapePriorF1 = 0.681, kShapePriorP = 0.615, kShapePriorR = 0.823;
constexpr double kTolerance = 0.005;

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
  EXPECT_EQ(missing_parts, 22);  // MISSING_PARTS.txt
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
}

}  // namespace
}  // namespace rar
