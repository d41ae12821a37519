// The geometric contact predictor on hand-made meshes whose distances are known exactly.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "mesh_fixture.hpp"
#include "predictors/surface_distance.hpp"
#include "rar/mesh.hpp"
#include "rar/predictors.hpp"
#include "support.hpp"

namespace rar {
namespace {

using test::box_obj;
using test::Point;

// Six parts, metres:
//   0: cube [0, .1]^3
//   1: cube beside 0, sharing its face x = .1                      -> d(0,1) = 0
//   2: cube at x in [.3, .4]                                        -> d(1,2) = .1 (> cap)
//   3: above 2 with a 5 mm gap                                      -> d(2,3) = .005
//   4: a rod along z through the middle of 0                        -> d(0,4) = 0 (crossing)
//   5: beside 3, 10 mm off in both x and y: nearest are two edges   -> d(3,5) = .01 * sqrt(2)
test::FixtureItem six_parts() {
  test::FixtureItem it;
  it.name = "boxes";
  it.parts = {{box_obj({0, 0, 0}, {.1, .1, .1})},           {box_obj({.1, 0, 0}, {.2, .1, .1})},
              {box_obj({.3, 0, 0}, {.4, .1, .1})},          {box_obj({.3, .105, 0}, {.4, .2, .1})},
              {box_obj({.04, .04, -.05}, {.06, .06, .15})}, {box_obj({.41, .21, 0}, {.5, .3, .1})}};
  it.connections = {{0, 1}, {0, 4}, {2, 3}, {1, 2}};
  return it;
}

// Bounding box of everything: x [0, .5], y [0, .3], z [-.05, .15].
const double kDiagonal = std::sqrt(.5 * .5 + .3 * .3 + .2 * .2);

class GeometricTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dataset_ = test::write_dataset(dir_.path() / "data", {six_parts()});
    item_ = &dataset_.items().at(0);
  }
  test::TempDir dir_;
  Dataset dataset_;
  const Item* item_ = nullptr;
};

TEST_F(GeometricTest, MeasuresKnownDistancesExactly) {
  const PairDistances d = compute_pair_distances(*item_);
  ASSERT_EQ(d.parts_ct, 6);
  EXPECT_NEAR(d.diagonal, kDiagonal, 1e-6);  // assimp reads single precision
  EXPECT_DOUBLE_EQ(d.cap, 0.05 * d.diagonal);
  EXPECT_EQ(d.at(0, 1), 0.0) << "faces in contact";
  EXPECT_EQ(d.at(0, 4), 0.0) << "a rod through a box";
  EXPECT_NEAR(d.at(2, 3), 0.005, 1e-6) << "face to face";
  EXPECT_NEAR(d.at(3, 5), 0.01 * std::sqrt(2.0), 1e-6) << "edge to edge";
  EXPECT_EQ(d.at(1, 2), PairDistances::kFar) << "0.1 m is beyond the cap";
  EXPECT_EQ(d.at(0, 5), PairDistances::kFar);
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_EQ(d.at(i, j), d.at(j, i));
  EXPECT_TRUE(d.missing_parts.empty());
}

TEST_F(GeometricTest, DistanceDoesNotDependOnMeshPlacementOrRotation) {
  // The same two parts turned 30 degrees about z together and moved far from the origin:
  // the gap between them stays 5 mm.
  const double a = M_PI / 6;
  const Point shift{12.0, -7.0, 3.0};
  auto lo_hi = [&](Point lo, Point hi) {
    // rotate both boxes about the centre of the pair, by rotating each box's centre
    const Point pivot{.35, .1025, .05};
    const Point c{(lo[0] + hi[0]) / 2 - pivot[0], (lo[1] + hi[1]) / 2 - pivot[1], 0};
    const Point moved{pivot[0] + std::cos(a) * c[0] - std::sin(a) * c[1] - (lo[0] + hi[0]) / 2,
                      pivot[1] + std::sin(a) * c[0] + std::cos(a) * c[1] - (lo[1] + hi[1]) / 2, 0};
    return box_obj(lo, hi, a, {moved[0] + shift[0], moved[1] + shift[1], shift[2]});
  };
  test::FixtureItem it;
  it.name = "turned";
  it.parts = {{lo_hi({.3, 0, 0}, {.4, .1, .1})}, {lo_hi({.3, .105, 0}, {.4, .2, .1})}};
  const Dataset ds = test::write_dataset(dir_.path() / "turned", {it});
  const PairDistances d = compute_pair_distances(ds.items().at(0));
  EXPECT_NEAR(d.at(0, 1), 0.005, 1e-6);
}

TEST_F(GeometricTest, ContactsAreNestedAndFollowTheThreshold) {
  const PairDistances d = compute_pair_distances(*item_);
  EXPECT_EQ(contacts_within(d, 0), (EdgeSet{{0, 1}, {0, 4}}));
  const double gap23 = 0.005 / kDiagonal, gap35 = 0.01 * std::sqrt(2.0) / kDiagonal;
  EXPECT_EQ(contacts_within(d, gap23 * 0.99), (EdgeSet{{0, 1}, {0, 4}}));
  EXPECT_EQ(contacts_within(d, gap23 * 1.01), (EdgeSet{{0, 1}, {0, 4}, {2, 3}}));
  EXPECT_EQ(contacts_within(d, gap35 * 1.01), (EdgeSet{{0, 1}, {0, 4}, {2, 3}, {3, 5}}));
  EdgeSet previous;
  for (double f : geometric_sweep_fractions()) {
    const EdgeSet now = contacts_within(d, f);
    EXPECT_TRUE(std::includes(now.begin(), now.end(), previous.begin(), previous.end()))
        << "a larger threshold dropped a pair at " << f;
    previous = now;
  }
}

TEST_F(GeometricTest, SweepRecallNeverFallsAsTheThresholdGrows) {
  const std::vector<const Item*> items{item_};
  const std::vector<PairDistances> d{compute_pair_distances(*item_)};
  const auto curve = sweep_thresholds(items, d, geometric_sweep_fractions());
  ASSERT_EQ(curve.size(), geometric_sweep_fractions().size());
  for (std::size_t k = 1; k < curve.size(); ++k) {
    EXPECT_GE(curve[k].score.overall.recall, curve[k - 1].score.overall.recall);
    EXPECT_GE(curve[k].score.overall.predicted(), curve[k - 1].score.overall.predicted());
  }
  // Truth {01, 04, 23, 12}: at 0 two of four are found, with no false positive.
  EXPECT_DOUBLE_EQ(curve[0].score.overall.recall, 0.5);
  EXPECT_DOUBLE_EQ(curve[0].score.overall.precision, 1.0);
  // At 2 % of the diagonal (12.3 mm) 2-3 is in; at 3 % (18.5 mm) 3-5 too.
  auto at = [&](double f) {
    return std::find_if(curve.begin(), curve.end(),
                        [f](const SweepPoint& p) { return p.fraction == f; });
  };
  ASSERT_NE(at(0.02), curve.end());
  ASSERT_NE(at(0.03), curve.end());
  EXPECT_DOUBLE_EQ(at(0.02)->score.overall.recall, 0.75);
  EXPECT_DOUBLE_EQ(at(0.02)->score.overall.precision, 1.0);
  EXPECT_DOUBLE_EQ(at(0.03)->score.overall.recall, 0.75);
  EXPECT_DOUBLE_EQ(at(0.03)->score.overall.precision, 0.75);
}

TEST_F(GeometricTest, DisagreementsListFarTruthAndCloseOthers) {
  const PairDistances d = compute_pair_distances(*item_);
  const auto list = contact_disagreements(*item_, d, 0.03);
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].pair, Edge(1, 2));
  EXPECT_TRUE(list[0].in_truth);
  EXPECT_EQ(list[0].fraction, PairDistances::kFar);
  EXPECT_EQ(list[1].pair, Edge(3, 5));
  EXPECT_FALSE(list[1].in_truth);
  EXPECT_NEAR(list[1].fraction, 0.01 * std::sqrt(2.0) / kDiagonal, 1e-6);
}

TEST_F(GeometricTest, LabelSwapsFindSwappedPartIds) {
  // Annotate with parts 2 and 5 swapped: truth {0-1, 0-4, 3-5} where the geometry says
  // {0-1, 0-4, 2-3}. One swap (2 <-> 5) reconciles them; the true labels need none.
  test::FixtureItem it = six_parts();
  it.name = "swapped";
  it.connections = {{0, 1}, {0, 4}, {3, 5}};
  const Dataset ds = test::write_dataset(dir_.path() / "swapped", {it});
  const Item& item = ds.items().at(0);
  const PairDistances d = compute_pair_distances(item);
  const auto swaps = label_swaps(item, d, 0.02);
  ASSERT_EQ(swaps.size(), 1u);
  EXPECT_EQ(swaps[0].a, 2);
  EXPECT_EQ(swaps[0].b, 5);
  EXPECT_NEAR(swaps[0].f1_before, 2.0 / 3, 1e-12);
  EXPECT_DOUBLE_EQ(swaps[0].f1_after, 1.0);

  test::FixtureItem right = six_parts();
  right.name = "right";
  right.connections = {{0, 1}, {0, 4}, {2, 3}};
  const Dataset ok = test::write_dataset(dir_.path() / "right", {right});
  EXPECT_TRUE(
      label_swaps(ok.items().at(0), compute_pair_distances(ok.items().at(0)), 0.02).empty());
}

TEST_F(GeometricTest, MissingMeshIsInNoContactAndReported) {
  test::FixtureItem it = six_parts();
  it.name = "missing";
  it.parts[1].obj.clear();  // the cube touching part 0
  const Dataset ds = test::write_dataset(dir_.path() / "missing", {it});
  const Item& item = ds.items().at(0);
  ASSERT_EQ(item.assets.missing_parts, std::vector<int>{1});
  const PairDistances d = compute_pair_distances(item);
  EXPECT_EQ(d.missing_parts, std::vector<int>{1});
  for (int j = 0; j < 6; ++j) EXPECT_EQ(d.at(1, j), PairDistances::kFar);
  EXPECT_EQ(d.at(0, 4), 0.0);
  EXPECT_EQ(contacts_within(d, 0.05), (EdgeSet{{0, 4}, {2, 3}, {3, 5}}));
}

TEST_F(GeometricTest, UnreadableMeshNamesItemAndFile) {
  test::FixtureItem it = six_parts();
  it.name = "broken";
  it.parts[2].obj = "v 0 0 0\nv 1 0 0\nf 1 2 7\n";  // face indexes a vertex that is not there
  const Dataset ds = test::write_dataset(dir_.path() / "broken", {it});
  try {
    compute_pair_distances(ds.items().at(0));
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("Chair/broken"), std::string::npos) << what;
    EXPECT_NE(what.find("02.obj"), std::string::npos) << what;
  }
}

TEST_F(GeometricTest, CacheIsKeyedByMeshContent) {
  ContactOptions opt;
  opt.cache_dir = dir_.path() / "work";
  const PairDistances first = compute_pair_distances(*item_, opt);
  ASSERT_TRUE(std::filesystem::exists(opt.cache_dir / "contacts"));
  const PairDistances again = compute_pair_distances(*item_, opt);
  EXPECT_EQ(again.distance, first.distance);
  EXPECT_EQ(again.diagonal, first.diagonal);

  // Move part 3 up by 5 mm more: same item, same file names, new content, new distance.
  test::FixtureItem moved = six_parts();
  moved.parts[3].obj = box_obj({.3, .11, 0}, {.4, .2, .1});
  const Dataset ds = test::write_dataset(dir_.path() / "moved", {moved});
  const PairDistances changed = compute_pair_distances(ds.items().at(0), opt);
  EXPECT_NEAR(changed.at(2, 3), 0.01, 1e-6);

  // A damaged cache file is ignored and rewritten.
  for (const auto& f : std::filesystem::directory_iterator(opt.cache_dir / "contacts"))
    test::write_text(f.path(), "{not json");
  const PairDistances rebuilt = compute_pair_distances(*item_, opt);
  EXPECT_NEAR(rebuilt.at(2, 3), 0.005, 1e-6);
}

TEST_F(GeometricTest, PredictorIsRegisteredAndUsesItsThreshold) {
  ASSERT_TRUE(is_predictor("geometric"));
  const auto p = make_predictor("geometric");
  EXPECT_EQ(p->name(), "geometric");
  EXPECT_EQ(p->predict(*item_, dataset_),
            contacts_within(compute_pair_distances(*item_), kGeometricThreshold));
  const auto wide = make_geometric_predictor(0.05);
  EXPECT_EQ(wide->predict(*item_, dataset_), (EdgeSet{{0, 1}, {0, 4}, {2, 3}, {3, 5}}));
  EXPECT_THROW(make_geometric_predictor(0.2), std::invalid_argument);
  EXPECT_THROW(make_geometric_predictor(-0.01), std::invalid_argument);
}

TEST(SurfaceDistance, AgreesWithBruteForceOnATiltedPair) {
  // Two boxes, one turned 20 degrees about z, 3 cm apart at their nearest corner-to-face.
  // The tree search must find the same minimum as trying every triangle pair.
  test::TempDir dir;
  test::write_text(dir.path() / "a.obj", box_obj({0, 0, 0}, {.2, .1, .05}));
  test::write_text(dir.path() / "b.obj", box_obj({.25, 0, 0}, {.45, .1, .05}, 0.35));
  const TriangleMesh a = load_mesh(dir.path() / "a.obj"), b = load_mesh(dir.path() / "b.obj");
  const Vec3 origin{.2, .05, .025};
  const geometry::SurfaceTree ta(a, origin), tb(b, origin);
  const double tree = geometry::surface_distance(ta, tb, 1.0);
  double brute = 1e9;
  for (std::size_t i = 0; i < a.triangles.size(); ++i)
    for (std::size_t j = 0; j < b.triangles.size(); ++j) {
      TriangleMesh ma, mb;
      ma.vertices = a.vertices;
      ma.triangles = {a.triangles[i]};
      mb.vertices = b.vertices;
      mb.triangles = {b.triangles[j]};
      brute = std::min(brute, geometry::surface_distance(geometry::SurfaceTree(ma, origin),
                                                         geometry::SurfaceTree(mb, origin), 1.0));
    }
  EXPECT_NEAR(tree, brute, 1e-9);
  // The nearest corner of b lies at x = .35 - .1 cos(.35) - .05 sin(.35) (a's face is x = .2).
  EXPECT_NEAR(tree, .35 - .1 * std::cos(.35) - .05 * std::sin(.35) - .2, 1e-6);
  // Below the true distance the cap reports "far".
  EXPECT_EQ(geometry::surface_distance(ta, tb, tree * 0.99), PairDistances::kFar);
}

}  // namespace
}  // namespace rar
