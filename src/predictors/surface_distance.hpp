// Exact minimum distance between two triangle surfaces (private to the predictors stage).
//
// Bullet does the geometry: each part's triangles go into a btDbvt AABB tree, a
// branch-and-bound walk over two trees finds the triangle pairs that can be nearer than the
// best distance so far, and Bullet's GJK (btGjkEpaSolver2) measures each such pair exactly.
// Triangles are convex, so GJK is exact for them even though the parts are not.
// Bullet is kept out of this header so that only surface_distance.cpp pays for it.
#pragma once

#include <memory>

#include "rar/mesh.hpp"

namespace rar::geometry {

class SurfaceTree {
 public:
  // Bullet works in single precision, so vertices are stored relative to `origin` (the
  // item's centre): coordinates stay small and keep ~1e-7 m resolution.
  SurfaceTree(const TriangleMesh& mesh, const Vec3& origin);
  ~SurfaceTree();
  SurfaceTree(SurfaceTree&&) noexcept;
  SurfaceTree& operator=(SurfaceTree&&) noexcept;

  int triangles() const;

  struct Impl;

 private:
  friend double surface_distance(const SurfaceTree&, const SurfaceTree&, double);
  std::unique_ptr<Impl> impl_;
};

// The minimum distance between the two surfaces when it is <= cap, else +infinity;
// 0 when they touch or cross. Both trees must share the same origin.
double surface_distance(const SurfaceTree& a, const SurfaceTree& b, double cap);

// Statistics of the last calls on this thread (for the benchmark and tests).
struct DistanceStats {
  long triangle_pairs = 0;  // GJK calls
  long gjk_failures = 0;    // GJK gave neither a distance nor penetration
};
DistanceStats& thread_distance_stats();

}  // namespace rar::geometry
