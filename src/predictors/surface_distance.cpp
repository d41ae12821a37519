#include "predictors/surface_distance.hpp"

#include <BulletCollision/BroadphaseCollision/btDbvt.h>
#include <BulletCollision/CollisionShapes/btTriangleShape.h>
#include <BulletCollision/NarrowPhaseCollision/btGjkEpa2.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

namespace rar::geometry {
namespace {

// Bullet's GJK has absolute tolerances tuned for game units (it calls two shapes touching
// below 1e-4 and stops when a support point moves by less than 1e-2). In metres those are
// 0.1 mm and 1 cm, far too coarse for a contact threshold; in millimetres they are 0.1 um and
// 10 um, well below any threshold the sweep uses.
constexpr double kUnitsPerMetre = 1000.0;

// btDbvt::optimizeTopDown splits top-down and finishes groups smaller than this bottom up,
// which costs O(k^3) per group of k: with Bullet's default of 128, building the trees took
// 3.5x longer on the real data (47 s against 13 s summed over items, on a loaded machine)
// while the queries measured as many triangle pairs either way (docs/PERFORMANCE.md).
constexpr int kBottomUpBelow = 4;

void* leaf_data(int triangle) {
  return reinterpret_cast<void*>(static_cast<std::intptr_t>(triangle));
}
int leaf_triangle(const btDbvtNode* n) {
  return static_cast<int>(reinterpret_cast<std::intptr_t>(n->data));
}

// Distance between two axis-aligned boxes (0 when they overlap): a lower bound for the
// distance of anything inside them.
btScalar box_distance(const btDbvtVolume& a, const btDbvtVolume& b) {
  btScalar sq = 0;
  for (int k = 0; k < 3; ++k) {
    btScalar gap = std::max({btScalar(0), a.Mins()[k] - b.Maxs()[k], b.Mins()[k] - a.Maxs()[k]});
    sq += gap * gap;
  }
  return std::sqrt(sq);
}

btScalar box_extent(const btDbvtVolume& v) { return v.Lengths().length2(); }

}  // namespace

struct SurfaceTree::Impl {
  std::vector<btVector3> vertices;  // millimetres, relative to the origin
  std::vector<std::array<int, 3>> triangles;
  btDbvt tree;

  // Distance between triangles ta of this tree and tb of `other`, in millimetres.
  btScalar triangle_distance(int ta, const Impl& other, int tb) const {
    const auto& a = triangles[ta];
    const auto& b = other.triangles[tb];
    btTriangleShape sa(vertices[a[0]], vertices[a[1]], vertices[a[2]]);
    btTriangleShape sb(other.vertices[b[0]], other.vertices[b[1]], other.vertices[b[2]]);
    sa.setMargin(0);
    sb.setMargin(0);
    btTransform identity;
    identity.setIdentity();
    const btVector3 guess = (other.vertices[b[0]] - vertices[a[0]]);
    btGjkEpaSolver2::sResults r;
    DistanceStats& stats = thread_distance_stats();
    ++stats.triangle_pairs;
    if (btGjkEpaSolver2::Distance(&sa, identity, &sb, identity, guess, r)) return r.distance;
    // Penetrating: the triangles cross or touch. GJK_Failed means the iteration did not
    // converge, which for two triangles happens when they touch (Bullet's own reading).
    if (r.status != btGjkEpaSolver2::sResults::Penetrating) ++stats.gjk_failures;
    return 0;
  }
};

SurfaceTree::SurfaceTree(const TriangleMesh& mesh, const Vec3& origin)
    : impl_(std::make_unique<Impl>()) {
  auto& im = *impl_;
  im.vertices.reserve(mesh.vertices.size());
  for (const Vec3& v : mesh.vertices)
    im.vertices.emplace_back(btScalar((v[0] - origin[0]) * kUnitsPerMetre),
                             btScalar((v[1] - origin[1]) * kUnitsPerMetre),
                             btScalar((v[2] - origin[2]) * kUnitsPerMetre));
  im.triangles.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) {
    const btVector3 &p = im.vertices[t[0]], &q = im.vertices[t[1]], &r = im.vertices[t[2]];
    // A zero-area triangle adds no surface; its edges belong to its neighbours.
    if ((q - p).cross(r - p).length2() == 0) continue;
    const int index = static_cast<int>(im.triangles.size());
    im.triangles.push_back(t);
    btVector3 lo = p, hi = p;
    lo.setMin(q);
    lo.setMin(r);
    hi.setMax(q);
    hi.setMax(r);
    im.tree.insert(btDbvtVolume::FromMM(lo, hi), leaf_data(index));
  }
  // Inserting leaves one by one gives a tree shaped by input order; a top-down rebuild
  // gives the balanced, tight boxes the branch-and-bound walk depends on.
  im.tree.optimizeTopDown(kBottomUpBelow);
}

SurfaceTree::~SurfaceTree() = default;
SurfaceTree::SurfaceTree(SurfaceTree&&) noexcept = default;
SurfaceTree& SurfaceTree::operator=(SurfaceTree&&) noexcept = default;

int SurfaceTree::triangles() const { return static_cast<int>(impl_->triangles.size()); }

double surface_distance(const SurfaceTree& ta, const SurfaceTree& tb, double cap) {
  constexpr double kFar = std::numeric_limits<double>::infinity();
  const SurfaceTree::Impl& a = *ta.impl_;
  const SurfaceTree::Impl& b = *tb.impl_;
  if (!a.tree.m_root || !b.tree.m_root) return kFar;
  const btScalar cap_units = static_cast<btScalar>(cap * kUnitsPerMetre);
  btScalar best = cap_units;
  bool found = false;

  // Depth-first branch and bound: a pair of boxes farther apart than the best distance so
  // far cannot hold a nearer triangle pair. The nearer child pair is visited first so that
  // `best` shrinks early.
  struct Task {
    const btDbvtNode* a;
    const btDbvtNode* b;
    btScalar bound;
  };
  std::vector<Task> stack;
  stack.push_back(
      {a.tree.m_root, b.tree.m_root, box_distance(a.tree.m_root->volume, b.tree.m_root->volume)});
  while (!stack.empty()) {
    const Task task = stack.back();
    stack.pop_back();
    if (task.bound > best) continue;
    if (task.a->isleaf() && task.b->isleaf()) {
      const btScalar d = a.triangle_distance(leaf_triangle(task.a), b, leaf_triangle(task.b));
      if (d <= best) {
        best = d;
        found = true;
        if (best == 0) break;
      }
      continue;
    }
    // Split the node with the larger box (a leaf cannot be split).
    const bool split_a =
        task.b->isleaf() ||
        (task.a->isinternal() && box_extent(task.a->volume) >= box_extent(task.b->volume));
    std::array<Task, 2> children;
    for (int c = 0; c < 2; ++c) {
      const btDbvtNode* na = split_a ? task.a->childs[c] : task.a;
      const btDbvtNode* nb = split_a ? task.b : task.b->childs[c];
      children[c] = {na, nb, box_distance(na->volume, nb->volume)};
    }
    if (children[0].bound < children[1].bound) std::swap(children[0], children[1]);
    for (const Task& c : children)
      if (c.bound <= best) stack.push_back(c);
  }
  return found ? static_cast<double>(best) / kUnitsPerMetre : kFar;
}

DistanceStats& thread_distance_stats() {
  thread_local DistanceStats stats;
  return stats;
}

}  // namespace rar::geometry
