// The shape-prior predictor: position-free features, the logistic fit, and leave-one-out.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "mesh_fixture.hpp"
#include "predictors/shape_prior.hpp"
#include "rar/mesh.hpp"
#include "rar/predictors.hpp"
#include "support.hpp"

namespace rar {
namespace {

using test::box_obj;
using test::Point;

TriangleMesh load_obj_text(const test::TempDir& dir, const std::string& name,
                           const std::string& text) {
  test::write_text(dir.path() / name, text);
  return load_mesh(dir.path() / name);
}

TEST(ShapeFeatures, ExtentsFollowThePartNotItsPose) {
  test::TempDir dir;
  const auto plain =
      shape_prior::describe_part(load_obj_text(dir, "a.obj", box_obj({0, 0, 0}, {.1, .3, .2})));
  const auto turned = shape_prior::describe_part(
      load_obj_text(dir, "b.obj", box_obj({0, 0, 0}, {.1, .3, .2}, 0.7, {4, -2, 1})));
  for (const auto& s : {plain, turned}) {
    EXPECT_NEAR(s.extents[0], .3, 1e-6);
    EXPECT_NEAR(s.extents[1], .2, 1e-6);
    EXPECT_NEAR(s.extents[2], .1, 1e-6);
    EXPECT_NEAR(s.area, 2 * (.03 + .02 + .06), 1e-6);
    EXPECT_NEAR(s.volume, .006, 1e-6);
  }
  EXPECT_TRUE(shape_prior::same_shape(plain, turned));
  const auto other =
      shape_prior::describe_part(load_obj_text(dir, "c.obj", box_obj({0, 0, 0}, {.1, .3, .25})));
  EXPECT_FALSE(shape_prior::same_shape(plain, other));
}

TEST(ShapeFeatures, PairFeaturesAreSymmetricAndIgnorePlacement) {
  test::TempDir dir;
  auto part = [&](const std::string& name, const std::string& obj) {
    return shape_prior::describe_part(load_obj_text(dir, name, obj));
  };
  const std::vector<shape_prior::PartShape> here{
      part("0.obj", box_obj({0, 0, 0}, {.8, .5, .02})),
      part("1.obj", box_obj({0, 0, 0}, {.04, .04, .4})),
      part("2.obj", box_obj({1, 0, 0}, {1.04, .04, .4}))};
  // The same parts elsewhere and turned: the legs swapped places, the top rotated.
  const std::vector<shape_prior::PartShape> there{
      part("3.obj", box_obj({0, 0, 0}, {.8, .5, .02}, 1.1, {3, 3, 3})),
      part("4.obj", box_obj({-5, 2, 0}, {-4.96, 2.04, .4})),
      part("5.obj", box_obj({0, 0, 0}, {.04, .04, .4}, 0.3))};
  ASSERT_EQ(shape_prior::pair_features(here, 0, 1).size(), shape_prior::feature_names().size());
  for (int a = 0; a < 3; ++a)
    for (int b = a + 1; b < 3; ++b) {
      const auto x = shape_prior::pair_features(here, a, b);
      const auto swapped = shape_prior::pair_features(here, b, a);
      const auto moved = shape_prior::pair_features(there, a, b);
      for (std::size_t k = 0; k < x.size(); ++k) {
        EXPECT_DOUBLE_EQ(x[k], swapped[k]) << shape_prior::feature_names()[k];
        EXPECT_NEAR(x[k], moved[k], 1e-5) << shape_prior::feature_names()[k];
      }
    }
  const auto& names = shape_prior::feature_names();
  const auto same = std::find(names.begin(), names.end(), "same_shape") - names.begin();
  EXPECT_EQ(shape_prior::pair_features(here, 1, 2)[same], 1.0);
  EXPECT_EQ(shape_prior::pair_features(here, 0, 1)[same], 0.0);
}

TEST(LogisticRegression, SolvesItsOwnOptimalityConditions) {
  // Two noisy features; the second is irrelevant.
  std::vector<std::vector<double>> x;
  std::vector<int> y;
  for (int i = 0; i < 200; ++i) {
    const double a = (i % 20) / 19.0, b = ((i * 7) % 13) / 12.0;
    x.push_back({a, b});
    y.push_back((a > 0.5) != (i % 9 == 0) ? 1 : 0);  // about one label in nine flipped
  }
  const double l2 = 0.5;
  const auto m = shape_prior::fit_logistic(x, y, l2);
  EXPECT_GT(m.weights[0], 1.0);
  EXPECT_LT(std::abs(m.weights[1]), std::abs(m.weights[0]) / 5);
  EXPECT_GT(m.probability({0.95, 0.5}), 0.8);
  EXPECT_LT(m.probability({0.05, 0.5}), 0.2);
  // Gradient of the penalized log-loss is zero at the fit: sum (p - y) z + l2 w = 0.
  std::vector<double> grad(3, 0.0);
  for (std::size_t r = 0; r < x.size(); ++r) {
    const double p = m.probability(x[r]);
    for (int k = 0; k < 2; ++k) grad[k] += (p - y[r]) * (x[r][k] - m.mean[k]) / m.scale[k];
    grad[2] += p - y[r];
  }
  for (int k = 0; k < 2; ++k) EXPECT_NEAR(grad[k] + l2 * m.weights[k], 0.0, 1e-8);
  EXPECT_NEAR(grad[2], 0.0, 1e-8);
  // A heavier penalty shrinks the weights.
  EXPECT_LT(std::abs(shape_prior::fit_logistic(x, y, 100.0).weights[0]), std::abs(m.weights[0]));
  EXPECT_THROW(shape_prior::fit_logistic({}, {}, 1.0), std::invalid_argument);
  EXPECT_THROW(shape_prior::fit_logistic({{1.0}, {1.0, 2.0}}, {0, 1}, 1.0), std::invalid_argument);
}

// Tables: a top, `legs` legs and a brace, spread apart (placement must not matter). `truth`
// picks the connections from the parts' roles.
enum class Teach { TopToLegs, LegsToBrace };
test::FixtureItem table(const std::string& name, int legs, double scale, Teach teach) {
  test::FixtureItem it;
  it.category = "Table";
  it.name = name;
  it.parts.push_back({box_obj({0, 0, 0}, {.8 * scale, .5 * scale, .02 * scale})});
  for (int l = 0; l < legs; ++l)
    it.parts.push_back(
        {box_obj({l * 1.0, 2, 0}, {l * 1.0 + .04 * scale, 2 + .04 * scale, .4 * scale})});
  it.parts.push_back({box_obj({0, -3, 0}, {.6 * scale, -3 + .05 * scale, .03 * scale})});
  const int brace = legs + 1;
  for (int l = 1; l <= legs; ++l)
    it.connections.push_back(teach == Teach::TopToLegs ? std::pair{0, l} : std::pair{l, brace});
  return it;
}

std::vector<test::FixtureItem> tables(Teach teach) {
  return {table("t3", 3, 1.0, teach),     table("t4", 4, 1.2, teach), table("t5", 5, 0.8, teach),
          table("t4b", 4, 0.9, teach),    table("t6", 6, 1.1, teach), table("t3b", 3, 1.3, teach),
          table("target", 4, 1.05, teach)};
}

const Item& target_of(const Dataset& ds) { return *ds.find("Table/target"); }

TEST(ShapePrior, LearnsARoleFromTheOtherItems) {
  test::TempDir dir;
  const Dataset top = test::write_dataset(dir.path() / "top", tables(Teach::TopToLegs));
  const Dataset brace = test::write_dataset(dir.path() / "brace", tables(Teach::LegsToBrace));
  const auto p = make_predictor("shape-prior");
  EXPECT_EQ(p->name(), "shape-prior");
  // Target: top 0, legs 1-4, brace 5. Whatever the lesson, every pair it teaches is found
  // and no pair the other lesson teaches is; the top-brace pair (taught by neither, but
  // like the top-leg pairs in size) is left open.
  const EdgeSet from_top = p->predict(target_of(top), top);
  const EdgeSet from_brace = p->predict(target_of(brace), brace);
  for (int leg = 1; leg <= 4; ++leg) {
    EXPECT_TRUE(std::binary_search(from_top.begin(), from_top.end(), Edge{0, leg}));
    EXPECT_FALSE(std::binary_search(from_top.begin(), from_top.end(), Edge{leg, 5}));
    EXPECT_TRUE(std::binary_search(from_brace.begin(), from_brace.end(), Edge{leg, 5}));
    EXPECT_FALSE(std::binary_search(from_brace.begin(), from_brace.end(), Edge{0, leg}));
    for (int other = leg + 1; other <= 4; ++other) {
      EXPECT_FALSE(std::binary_search(from_top.begin(), from_top.end(), Edge{leg, other}));
      EXPECT_FALSE(std::binary_search(from_brace.begin(), from_brace.end(), Edge{leg, other}));
    }
  }
}

TEST(ShapePrior, NeverSeesTheTargetsTruth) {
  test::TempDir dir;
  auto items = tables(Teach::TopToLegs);
  const Dataset honest = test::write_dataset(dir.path() / "honest", items);
  // The target's annotation turned upside down: legs to brace, and the legs to each other.
  items.back().connections = {{1, 5}, {2, 5}, {3, 5}, {4, 5}, {1, 2}, {3, 4}};
  const Dataset flipped = test::write_dataset(dir.path() / "flipped", items);
  // Separate predictor objects, so that no memo is shared between the two runs.
  const EdgeSet a = make_shape_prior_predictor()->predict(target_of(honest), honest);
  const EdgeSet b = make_shape_prior_predictor()->predict(target_of(flipped), flipped);
  EXPECT_EQ(a, b);
  // While the same flip on a training item does reach the model: its labels now disagree
  // with the rest, so the fitted weights move.
  std::vector<shape_prior::ItemPairs> pairs;
  std::vector<shape_prior::TrainingItem> train_honest, train_flipped;
  for (const Dataset* ds : {&honest, &flipped})
    for (const Item& item : ds->items())
      pairs.push_back(shape_prior::item_pairs(item, shape_prior::describe_item(item, 1)));
  const std::size_t n = honest.items().size();
  for (std::size_t k = 0; k < n; ++k) {
    train_honest.push_back({&honest.items()[k], &pairs[k]});
    train_flipped.push_back({&flipped.items()[k], &pairs[n + k]});
  }
  const auto m1 = shape_prior::train(train_honest, 1.0),
             m2 = shape_prior::train(train_flipped, 1.0);
  double moved = 0;
  for (std::size_t k = 0; k < m1.model.weights.size(); ++k)
    moved += std::abs(m1.model.weights[k] - m2.model.weights[k]);
  EXPECT_GT(moved, 0.1);
}

TEST(ShapePrior, PartsWithoutMeshArePredictedInNoPair) {
  test::TempDir dir;
  auto items = tables(Teach::TopToLegs);
  items.back().parts[2].obj.clear();
  const Dataset ds = test::write_dataset(dir.path() / "data", items);
  ASSERT_EQ(target_of(ds).assets.missing_parts, std::vector<int>{2});
  const EdgeSet e = make_shape_prior_predictor()->predict(target_of(ds), ds);
  EXPECT_FALSE(e.empty());
  for (const Edge& pair : e) EXPECT_TRUE(pair.first != 2 && pair.second != 2);
}

TEST(ShapePrior, FeatureCacheGivesTheSameAnswer) {
  test::TempDir dir;
  const Dataset ds = test::write_dataset(dir.path() / "data", tables(Teach::TopToLegs));
  ShapePriorOptions opt;
  opt.cache_dir = dir.path() / "work";
  const EdgeSet cold = make_shape_prior_predictor(opt)->predict(target_of(ds), ds);
  ASSERT_TRUE(std::filesystem::exists(opt.cache_dir / "shapes"));
  const EdgeSet warm = make_shape_prior_predictor(opt)->predict(target_of(ds), ds);
  EXPECT_EQ(cold, warm);
  EXPECT_EQ(cold, make_shape_prior_predictor()->predict(target_of(ds), ds));
}

}  // namespace
}  // namespace rar
