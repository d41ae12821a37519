// Interchangeable parts from meshes, on fixture meshes written here: a box and its rotated
// copy are equal, a scaled box is not, a chiral shape and its mirror are twins (not equal),
// and the derived classes match a fixture's geometric_equivalence_relation.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "rar/mesh.hpp"
#include "rar/tree.hpp"
#include "support.hpp"

namespace rar {
namespace {

using Tri = std::array<int, 3>;

struct Shape {
  std::vector<Vec3> v;
  std::vector<Tri> f;
};

// An axis-aligned box [lo, hi] as 12 triangles.
void add_box(Shape& s, Vec3 lo, Vec3 hi) {
  const int b = static_cast<int>(s.v.size());
  for (int i = 0; i < 8; ++i)
    s.v.push_back({i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]});
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    s.f.push_back({b + q[0], b + q[1], b + q[2]});
    s.f.push_back({b + q[0], b + q[2], b + q[3]});
  }
}

// Three arms of different lengths from one corner: no mirror symmetry.
Shape tripod() {
  Shape s;
  add_box(s, {0, 0, 0}, {0.30, 0.02, 0.02});
  add_box(s, {0, 0, 0}, {0.02, 0.20, 0.02});
  add_box(s, {0, 0, 0}, {0.02, 0.02, 0.10});
  return s;
}

Shape box(double scale = 1) {
  Shape s;
  add_box(s, {0, 0, 0}, {0.4 * scale, 0.1 * scale, 0.03 * scale});
  return s;
}

// Rotates by `angle` about the unit axis (x, y, z) and moves by t.
Shape moved(Shape s, Vec3 axis, double angle, Vec3 t) {
  const double n = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  for (auto& a : axis) a /= n;
  const double c = std::cos(angle), si = std::sin(angle), C = 1 - c;
  const double x = axis[0], y = axis[1], z = axis[2];
  const double r[3][3] = {{c + x * x * C, x * y * C - z * si, x * z * C + y * si},
                          {y * x * C + z * si, c + y * y * C, y * z * C - x * si},
                          {z * x * C - y * si, z * y * C + x * si, c + z * z * C}};
  for (auto& p : s.v) {
    Vec3 q{};
    for (int i = 0; i < 3; ++i) q[i] = r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i];
    p = q;
  }
  return s;
}

Shape mirror(Shape s) {
  for (auto& p : s.v) p[0] = -p[0];
  for (auto& f : s.f) std::swap(f[1], f[2]);
  return s;
}

// The same surface with its faces in another order (the face lists differ: no Kabsch).
Shape reorder(Shape s) {
  std::reverse(s.f.begin(), s.f.end());
  for (auto& f : s.f) std::rotate(f.begin(), f.begin() + 1, f.end());
  return s;
}

void write_obj(const std::filesystem::path& p, const Shape& s) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream out(p);
  out.precision(17);
  for (const auto& v : s.v) out << "v " << v[0] << " " << v[1] << " " << v[2] << "\n";
  for (const auto& f : s.f) out << "f " << f[0] + 1 << " " << f[1] + 1 << " " << f[2] + 1 << "\n";
}

class Equivalence : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto dir = tmp.path() / "parts" / "Chair" / "fix";
    write_obj(dir / "00.obj", box());
    write_obj(dir / "01.obj", moved(box(), {1, 2, 3}, 0.7, {0.5, -0.2, 0.1}));  // same faces
    write_obj(dir / "02.obj", box(1.1));                                        // scaled
    write_obj(dir / "03.obj", tripod());
    write_obj(dir / "04.obj", moved(mirror(tripod()), {0, 1, 0}, 1.1, {1, 0, 0}));  // mirror
    write_obj(dir / "05.obj", reorder(moved(tripod(), {-1, 0.5, 2}, 2.3, {0, 1, 0})));
    std::ofstream(tmp.path() / "main_data.json")
        << R"([{"category": "Chair", "name": "fix", "parts_ct": 6,
                "assembly_tree": [[0, 1, 2], [3, 4, 5]], "connection_relation": [[0, 1]],
                "geometric_equivalence_relation": {"0": ["1"], "3": ["5"], "5": ["3"]}},
               {"category": "Chair", "name": "gap", "parts_ct": 2,
                "assembly_tree": [0, 1], "connection_relation": [[0, 1]]}])";
    write_obj(tmp.path() / "parts" / "Chair" / "gap" / "00.obj", box());
    ds = Dataset::load(tmp.path());
  }
  test::TempDir tmp;
  Dataset ds;
};

TEST_F(Equivalence, PairsByHand) {
  const auto dir = tmp.path() / "parts" / "Chair" / "fix";
  const PairMatch rotated = compare_part_meshes(dir / "00.obj", dir / "01.obj");
  EXPECT_TRUE(rotated.equal) << rotated.hausdorff;
  EXPECT_LT(rotated.hausdorff, 1e-6);
  const PairMatch scaled = compare_part_meshes(dir / "00.obj", dir / "02.obj");
  EXPECT_FALSE(scaled.equal);
  EXPECT_FALSE(scaled.mirror);
  const PairMatch twin = compare_part_meshes(dir / "03.obj", dir / "04.obj");
  EXPECT_FALSE(twin.equal) << twin.hausdorff;
  EXPECT_TRUE(twin.mirror) << twin.mirrored;
  EXPECT_GT(twin.hausdorff, 1e-3);
  const PairMatch reordered = compare_part_meshes(dir / "03.obj", dir / "05.obj");
  EXPECT_TRUE(reordered.equal) << reordered.hausdorff;  // through PCA frames and ICP
}

TEST_F(Equivalence, DerivedClassesMatchTheOfficialFieldAndAreCached) {
  const Item& fix = *ds.find("Chair/fix");
  EquivalenceOptions o;
  o.cache_dir = tmp.path() / "work";
  const ItemEquivalence e = derive_equivalence(fix, o);
  EXPECT_FALSE(e.cached);
  EXPECT_TRUE(e.classes.complete);
  EXPECT_EQ(e.classes.class_of, official_classes(fix).class_of);
  EXPECT_EQ(e.classes.groups(), (std::vector<std::vector<int>>{{0, 1}, {3, 5}}));
  EXPECT_EQ(e.classes.mirror_twins, (std::vector<std::pair<int, int>>{{3, 4}, {4, 5}}));
  EXPECT_EQ(e.tolerance, 1e-3);
  const ItemEquivalence again = derive_equivalence(fix, o);
  EXPECT_TRUE(again.cached);
  EXPECT_EQ(again.classes.class_of, e.classes.class_of);
  EXPECT_EQ(again.classes.mirror_twins, e.classes.mirror_twins);
  // Another tolerance is another cache entry.
  o.tolerance = 2e-3;
  EXPECT_FALSE(derive_equivalence(fix, o).cached);
  // The official field wins where it is present.
  std::map<std::string, PartClasses> derived{{fix.id(), identity_classes(6)}};
  EXPECT_EQ(item_classes(fix, &derived).source, "official");
}

TEST_F(Equivalence, AMissingMeshMarksTheItemIncomplete) {
  const ItemEquivalence e = derive_equivalence(*ds.find("Chair/gap"));
  EXPECT_FALSE(e.classes.complete);
  EXPECT_EQ(e.classes.class_of, (std::vector<int>{0, 1}));
  EXPECT_TRUE(e.compared.empty());
}

}  // namespace
}  // namespace rar
