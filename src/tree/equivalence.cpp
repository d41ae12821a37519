// Interchangeable parts derived from the meshes (docs/METRICS.md, "Interchangeable parts"):
// weld, prefilter on area and principal extents, align by proper rotations (Kabsch on index
// correspondence when the face lists are identical, else the PCA frames under the 24 signed
// axis permutations, plus turns about near-degenerate axes, refined by ICP), accept when the
// symmetric Hausdorff distance of area-sampled points to the other surface is under the
// tolerance. A pair equal only as mirror images is a mirror twin: listed, never merged.
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <numeric>

#include "rar/log.hpp"
#include "rar/mesh.hpp"
#include "rar/plugin.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar {
using nlohmann::json;

namespace {

constexpr const char* kFormat = "rar-equivalence";
constexpr int kVersion = 1;

using M3 = std::array<Vec3, 3>;  // row-major

Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 mul(const Vec3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
Vec3 rot(const M3& r, const Vec3& v) { return {dot(r[0], v), dot(r[1], v), dot(r[2], v)}; }
M3 matmul(const M3& a, const M3& b) {
  M3 c{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) c[i][j] += a[i][k] * b[k][j];
  return c;
}
M3 transpose(const M3& a) {
  M3 t{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) t[i][j] = a[j][i];
  return t;
}
double det(const M3& a) { return dot(a[0], cross(a[1], a[2])); }

// Eigen-decomposition of a symmetric N x N matrix by cyclic Jacobi rotations: eigenvalues
// (descending) and the eigenvectors as columns of v.
template <int N>
void jacobi(std::array<std::array<double, N>, N> a, std::array<double, N>& w,
            std::array<std::array<double, N>, N>& v) {
  for (int i = 0; i < N; ++i)
    for (int j = 0; j < N; ++j) v[i][j] = i == j;
  for (int sweep = 0; sweep < 64; ++sweep) {
    double off = 0;
    for (int i = 0; i < N; ++i)
      for (int j = i + 1; j < N; ++j) off += a[i][j] * a[i][j];
    if (off < 1e-30) break;
    for (int p = 0; p < N; ++p)
      for (int q = p + 1; q < N; ++q) {
        if (std::abs(a[p][q]) < 1e-300) continue;
        const double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const double t = (theta >= 0 ? 1 : -1) / (std::abs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1 / std::sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < N; ++k) {  // a <- J^T a J
          const double akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < N; ++k) {
          const double apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
        for (int k = 0; k < N; ++k) {
          const double vkp = v[k][p], vkq = v[k][q];
          v[k][p] = c * vkp - s * vkq;
          v[k][q] = s * vkp + c * vkq;
        }
      }
  }
  std::array<int, N> order;
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int x, int y) { return a[x][x] > a[y][y]; });
  auto v0 = v;
  for (int k = 0; k < N; ++k) {
    w[k] = a[order[k]][order[k]];
    for (int i = 0; i < N; ++i) v[i][k] = v0[i][order[k]];
  }
}

// The proper rotation R minimising sum |R p_i - q_i|^2 (Horn's quaternion method; p and q
// centred).
M3 best_rotation(const std::vector<Vec3>& p, const std::vector<Vec3>& q) {
  M3 s{};
  for (std::size_t i = 0; i < p.size(); ++i)
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) s[a][b] += p[i][a] * q[i][b];
  const double xx = s[0][0], xy = s[0][1], xz = s[0][2], yx = s[1][0], yy = s[1][1], yz = s[1][2],
               zx = s[2][0], zy = s[2][1], zz = s[2][2];
  std::array<std::array<double, 4>, 4> n{{{xx + yy + zz, yz - zy, zx - xz, xy - yx},
                                          {yz - zy, xx - yy - zz, xy + yx, zx + xz},
                                          {zx - xz, xy + yx, -xx + yy - zz, yz + zy},
                                          {xy - yx, zx + xz, yz + zy, -xx - yy + zz}}};
  std::array<double, 4> w;
  std::array<std::array<double, 4>, 4> v;
  jacobi<4>(n, w, v);
  const double q0 = v[0][0], q1 = v[1][0], q2 = v[2][0], q3 = v[3][0];
  return {
      {{q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)},
       {2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)},
       {2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3}}};
}

class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
  double uniform() {  // [0, 1)
    std::uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return double((z ^ (z >> 31)) >> 11) * 0x1.0p-53;
  }

 private:
  std::uint64_t state_;
};

// A k-d tree over points, for nearest neighbours.
class KdTree {
 public:
  explicit KdTree(const std::vector<Vec3>& pts) : pts_(pts), idx_(pts.size()) {
    std::iota(idx_.begin(), idx_.end(), 0);
    build(0, idx_.size(), 0);
  }
  // Squared distance to the nearest point, and its index.
  std::pair<double, std::size_t> nearest(const Vec3& q) const {
    double best = std::numeric_limits<double>::infinity();
    std::size_t bi = 0;
    search(0, idx_.size(), 0, q, best, bi);
    return {best, bi};
  }

 private:
  void build(std::size_t lo, std::size_t hi, int axis) {
    if (hi - lo <= 1) return;
    const std::size_t mid = (lo + hi) / 2;
    std::nth_element(idx_.begin() + lo, idx_.begin() + mid, idx_.begin() + hi,
                     [&](std::size_t a, std::size_t b) { return pts_[a][axis] < pts_[b][axis]; });
    build(lo, mid, (axis + 1) % 3);
    build(mid + 1, hi, (axis + 1) % 3);
  }
  void search(std::size_t lo, std::size_t hi, int axis, const Vec3& q, double& best,
              std::size_t& bi) const {
    if (lo >= hi) return;
    const std::size_t mid = (lo + hi) / 2;
    const Vec3& p = pts_[idx_[mid]];
    const Vec3 d = sub(p, q);
    const double d2 = dot(d, d);
    if (d2 < best) best = d2, bi = idx_[mid];
    const double diff = q[axis] - p[axis];
    const int next = (axis + 1) % 3;
    if (diff < 0) {
      search(lo, mid, next, q, best, bi);
      if (diff * diff < best) search(mid + 1, hi, next, q, best, bi);
    } else {
      search(mid + 1, hi, next, q, best, bi);
      if (diff * diff < best) search(lo, mid, next, q, best, bi);
    }
  }
  const std::vector<Vec3>& pts_;
  std::vector<std::size_t> idx_;
};

// The point of triangle abc closest to p (Ericson, Real-Time Collision Detection, 5.1.5).
Vec3 closest_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3 bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return add(a, mul(ab, d1 / (d1 - d3)));
  const Vec3 cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return add(a, mul(ac, d2 / (d2 - d6)));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return add(b, mul(sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))));
  const double denom = 1 / (va + vb + vc);
  return add(a, add(mul(ab, vb * denom), mul(ac, vc * denom)));
}

// A uniform grid of a mesh's triangles, for distances from points to the surface.
class SurfaceGrid {
 public:
  explicit SurfaceGrid(const TriangleMesh& m) : m_(m) {
    const Vec3 size = m.bounds.size();
    h_ = std::max(norm(size) / 24, 1e-12);
    for (int k = 0; k < 3; ++k) dims_[k] = std::max(1, int(std::ceil(size[k] / h_)) + 1);
    cells_.resize(std::size_t(dims_[0]) * dims_[1] * dims_[2]);
    for (std::size_t t = 0; t < m.triangles.size(); ++t) {
      std::array<int, 3> lo, hi;
      for (int k = 0; k < 3; ++k) {
        double mn = m.vertices[m.triangles[t][0]][k], mx = mn;
        for (int v = 1; v < 3; ++v) {
          mn = std::min(mn, m.vertices[m.triangles[t][v]][k]);
          mx = std::max(mx, m.vertices[m.triangles[t][v]][k]);
        }
        lo[k] = cell(mn, k);
        hi[k] = cell(mx, k);
      }
      for (int x = lo[0]; x <= hi[0]; ++x)
        for (int y = lo[1]; y <= hi[1]; ++y)
          for (int z = lo[2]; z <= hi[2]; ++z) cells_[index(x, y, z)].push_back(int(t));
    }
    stamp_.assign(m.triangles.size(), 0);
  }
  // The distance from p to the surface, or `cap` when it is at least cap; *at is the
  // closest point when one nearer than cap was found.
  double distance(const Vec3& p, double cap, Vec3* at = nullptr) {
    ++now_;
    std::array<int, 3> c{cell(p[0], 0), cell(p[1], 1), cell(p[2], 2)};
    double best = cap;
    const int rmax = std::max({dims_[0], dims_[1], dims_[2]});
    for (int r = 0; r <= rmax; ++r) {
      if (best <= (r - 1) * h_) break;  // every cell of ring r is at least (r - 1) h away
      for (int x = c[0] - r; x <= c[0] + r; ++x)
        for (int y = c[1] - r; y <= c[1] + r; ++y)
          for (int z = c[2] - r; z <= c[2] + r; ++z) {
            if (std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])}) != r)
              continue;
            if (x < 0 || y < 0 || z < 0 || x >= dims_[0] || y >= dims_[1] || z >= dims_[2])
              continue;
            for (int t : cells_[index(x, y, z)]) {
              if (stamp_[t] == now_) continue;
              stamp_[t] = now_;
              const auto& tr = m_.triangles[t];
              const Vec3 q = closest_on_triangle(p, m_.vertices[tr[0]], m_.vertices[tr[1]],
                                                 m_.vertices[tr[2]]);
              const double d = norm(sub(p, q));
              if (d < best) {
                best = d;
                if (at) *at = q;
              }
            }
          }
    }
    return best;
  }

 private:
  int cell(double v, int k) const {
    return std::clamp(int(std::floor((v - m_.bounds.min[k]) / h_)), 0, dims_[k] - 1);
  }
  std::size_t index(int x, int y, int z) const {
    return (std::size_t(x) * dims_[1] + y) * dims_[2] + z;
  }
  const TriangleMesh& m_;
  double h_ = 1;
  std::array<int, 3> dims_{1, 1, 1};
  std::vector<std::vector<int>> cells_;
  std::vector<unsigned> stamp_;
  unsigned now_ = 0;
};

// One part ready for comparison.
struct Part {
  TriangleMesh mesh;  // welded
  double area = 0, diagonal = 0;
  Vec3 centroid{};
  M3 frame{};                 // rows: principal axes, largest variance first
  Vec3 spread{};              // eigenvalues of the covariance, descending
  Vec3 extent{};              // extent along each principal axis
  std::vector<Vec3> samples;  // area-sampled points, fixed seed
};

void compute_bounds(TriangleMesh& m) {
  m.bounds.min = m.bounds.max = m.vertices.empty() ? Vec3{0, 0, 0} : m.vertices[0];
  for (const auto& v : m.vertices)
    for (int k = 0; k < 3; ++k) {
      m.bounds.min[k] = std::min(m.bounds.min[k], v[k]);
      m.bounds.max[k] = std::max(m.bounds.max[k], v[k]);
    }
}

// Vertices closer than 1e-6 of the diagonal become one; degenerate triangles go.
TriangleMesh weld(const TriangleMesh& in) {
  TriangleMesh m;
  const double eps = std::max(norm(in.bounds.size()) * 1e-6, 1e-15);
  std::map<std::array<long long, 3>, int> at;
  std::vector<int> remap(in.vertices.size());
  for (std::size_t i = 0; i < in.vertices.size(); ++i) {
    std::array<long long, 3> key;
    for (int k = 0; k < 3; ++k) key[k] = std::llround(in.vertices[i][k] / eps);
    auto [it, fresh] = at.emplace(key, int(m.vertices.size()));
    if (fresh) m.vertices.push_back(in.vertices[i]);
    remap[i] = it->second;
  }
  for (const auto& t : in.triangles) {
    std::array<int, 3> r{remap[t[0]], remap[t[1]], remap[t[2]]};
    if (r[0] != r[1] && r[1] != r[2] && r[0] != r[2]) m.triangles.push_back(r);
  }
  compute_bounds(m);
  return m;
}

Part prepare(const TriangleMesh& raw, int samples) {
  Part p;
  p.mesh = weld(raw);
  const auto& v = p.mesh.vertices;
  std::vector<double> cum;
  Vec3 first{};
  M3 second{};
  for (const auto& t : p.mesh.triangles) {
    const Vec3 &a = v[t[0]], &b = v[t[1]], &c = v[t[2]];
    const double area = 0.5 * norm(cross(sub(b, a), sub(c, a)));
    p.area += area;
    cum.push_back(p.area);
    const Vec3 s = add(add(a, b), c);
    first = add(first, mul(s, area / 3));
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        second[i][j] += area / 12 * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + s[i] * s[j]);
  }
  p.diagonal = norm(p.mesh.bounds.size());
  if (p.area <= 0) return p;
  p.centroid = mul(first, 1 / p.area);
  std::array<std::array<double, 3>, 3> cov;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) cov[i][j] = second[i][j] / p.area - p.centroid[i] * p.centroid[j];
  std::array<double, 3> w;
  std::array<std::array<double, 3>, 3> e;
  jacobi<3>(cov, w, e);
  for (int k = 0; k < 3; ++k) {
    p.spread[k] = w[k];
    p.frame[k] = {e[0][k], e[1][k], e[2][k]};
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const auto& x : v) {
      const double d = dot(p.frame[k], x);
      lo = std::min(lo, d), hi = std::max(hi, d);
    }
    p.extent[k] = hi - lo;
  }
  SplitMix64 rng(0x243f6a8885a308d3ULL);  // fixed: the same mesh gives the same samples
  p.samples.reserve(samples);
  for (int s = 0; s < samples; ++s) {
    const double r = rng.uniform() * p.area;
    const std::size_t t = std::min<std::size_t>(
        std::upper_bound(cum.begin(), cum.end(), r) - cum.begin(), cum.size() - 1);
    double u = rng.uniform(), w2 = rng.uniform();
    if (u + w2 > 1) u = 1 - u, w2 = 1 - w2;
    const auto& tr = p.mesh.triangles[t];
    p.samples.push_back(
        add(v[tr[0]], add(mul(sub(v[tr[1]], v[tr[0]]), u), mul(sub(v[tr[2]], v[tr[0]]), w2))));
  }
  return p;
}

Part mirrored(const Part& p, int samples) {
  TriangleMesh m = p.mesh;
  for (auto& x : m.vertices) x[0] = -x[0];  // the winding is kept: the face lists still match
  compute_bounds(m);
  return prepare(m, samples);
}

bool near(double a, double b, double rel, double abs_floor) {
  return std::abs(a - b) <= rel * std::max(std::abs(a), std::abs(b)) + abs_floor;
}

bool prefilter(const Part& a, const Part& b, double rel, double tol_abs) {
  if (!near(a.area, b.area, rel, 0)) return false;
  for (int k = 0; k < 3; ++k)
    if (!near(a.extent[k], b.extent[k], rel, tol_abs)) return false;
  return true;
}

// x -> R (x - ca) + cb
struct Rigid {
  M3 r{};
  Vec3 ca{}, cb{};
  Vec3 operator()(const Vec3& x) const { return add(rot(r, sub(x, ca)), cb); }
};

double mean_sq(const std::vector<Vec3>& pts, const Rigid& t, const KdTree& tree, std::size_t step) {
  double s = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < pts.size(); i += step, ++n) s += tree.nearest(t(pts[i])).first;
  return n ? s / n : 0;
}

Rigid icp(const Part& a, const Part& b, Rigid t, const KdTree& tree, int iterations) {
  double last = std::numeric_limits<double>::infinity();
  for (int it = 0; it < iterations; ++it) {
    std::vector<Vec3> p, q;
    Vec3 cp{}, cq{};
    double err = 0;
    for (const auto& x : a.samples) {
      const Vec3 y = t(x);
      auto [d2, j] = tree.nearest(y);
      err += d2;
      p.push_back(x);
      q.push_back(b.samples[j]);
      cp = add(cp, x);
      cq = add(cq, b.samples[j]);
    }
    err /= double(p.size());
    cp = mul(cp, 1.0 / p.size());
    cq = mul(cq, 1.0 / q.size());
    for (auto& x : p) x = sub(x, cp);
    for (auto& y : q) y = sub(y, cq);
    t = Rigid{best_rotation(p, q), cp, cq};
    if (last - err <= 1e-12 * a.diagonal * a.diagonal) break;
    last = err;
  }
  return t;
}

// ICP refinement against b's surface: each sample of a is paired with the closest point of
// b's surface (not of b's samples), so that the fit is not limited by the sample spacing.
Rigid surface_icp(const Part& a, Rigid t, SurfaceGrid& gb, double cap, int iterations) {
  double last = std::numeric_limits<double>::infinity();
  for (int it = 0; it < iterations; ++it) {
    std::vector<Vec3> p, q;
    Vec3 cp{}, cq{};
    double err = 0;
    for (const auto& x : a.samples) {
      Vec3 y;
      const double d = gb.distance(t(x), cap, &y);
      if (d >= cap) continue;
      err += d * d;
      p.push_back(x);
      q.push_back(y);
      cp = add(cp, x);
      cq = add(cq, y);
    }
    if (p.size() < 3) break;
    err /= double(p.size());
    cp = mul(cp, 1.0 / p.size());
    cq = mul(cq, 1.0 / q.size());
    for (auto& x : p) x = sub(x, cp);
    for (auto& y : q) y = sub(y, cq);
    t = Rigid{best_rotation(p, q), cp, cq};
    if (last - err <= 1e-14 * a.diagonal * a.diagonal) break;
    last = err;
  }
  return t;
}

// Symmetric Hausdorff distance of the samples of each to the other's surface, under t.
double hausdorff(const Part& a, const Part& b, const Rigid& t, double cap, SurfaceGrid& ga,
                 SurfaceGrid& gb) {
  // b's surface, and a's surface moved by t (its inverse moves b's samples instead).
  const M3 rt = transpose(t.r);
  double h = 0;
  for (const auto& x : a.samples) {
    h = std::max(h, gb.distance(t(x), cap));
    if (h >= cap) return cap;
  }
  for (const auto& y : b.samples) {
    h = std::max(h, ga.distance(add(rot(rt, sub(y, t.cb)), t.ca), cap));
    if (h >= cap) return cap;
  }
  return h;
}

// The candidate rotations taking a's principal frame to b's: the proper ones among the 48
// signed axis permutations, and turns about an axis whose two companions are near-degenerate.
std::vector<M3> candidates(const Part& a, const Part& b) {
  std::vector<M3> out;
  std::array<int, 3> perm{0, 1, 2};
  std::vector<M3> base;
  do {
    for (int signs = 0; signs < 8; ++signs) {
      M3 s{};
      for (int k = 0; k < 3; ++k) s[k][perm[k]] = (signs >> k & 1) ? -1.0 : 1.0;
      // R = Fb^T S Fa: a's axis perm[k] goes to b's axis k
      const M3 r = matmul(matmul(transpose(b.frame), s), a.frame);
      if (det(r) > 0) base.push_back(s);
    }
  } while (std::next_permutation(perm.begin(), perm.end()));
  std::vector<int> turn_axes;
  for (int k = 0; k < 3; ++k) {
    const int i = (k + 1) % 3, j = (k + 2) % 3;
    if (near(a.spread[i], a.spread[j], 0.05, 0)) turn_axes.push_back(k);
  }
  for (const M3& s : base) {
    out.push_back(matmul(matmul(transpose(b.frame), s), a.frame));
    for (int k : turn_axes)
      for (int step = 1; step < 12; ++step) {
        const double ang = step * M_PI / 6, c = std::cos(ang), sn = std::sin(ang);
        M3 rot{};
        const int i = (k + 1) % 3, j = (k + 2) % 3;
        rot[k][k] = 1;
        rot[i][i] = c, rot[i][j] = -sn, rot[j][i] = sn, rot[j][j] = c;
        out.push_back(matmul(matmul(transpose(b.frame), matmul(s, rot)), a.frame));
      }
  }
  return out;
}

// The best proper alignment of a onto b, and its Hausdorff distance / diagonal.
double align(const Part& a, const Part& b, double cap_fraction) {
  const double diag = std::max(a.diagonal, b.diagonal);
  if (diag <= 0 || a.samples.empty() || b.samples.empty()) return cap_fraction;
  const double cap = cap_fraction * diag;
  double best = cap;
  SurfaceGrid ga(a.mesh), gb(b.mesh);
  // Identical face lists: the vertex indices correspond; Kabsch on them.
  if (a.mesh.triangles == b.mesh.triangles && a.mesh.vertices.size() == b.mesh.vertices.size()) {
    Vec3 ca{}, cb{};
    for (std::size_t i = 0; i < a.mesh.vertices.size(); ++i) {
      ca = add(ca, a.mesh.vertices[i]);
      cb = add(cb, b.mesh.vertices[i]);
    }
    ca = mul(ca, 1.0 / a.mesh.vertices.size());
    cb = mul(cb, 1.0 / b.mesh.vertices.size());
    std::vector<Vec3> p, q;
    for (std::size_t i = 0; i < a.mesh.vertices.size(); ++i) {
      p.push_back(sub(a.mesh.vertices[i], ca));
      q.push_back(sub(b.mesh.vertices[i], cb));
    }
    best = std::min(best, hausdorff(a, b, Rigid{best_rotation(p, q), ca, cb}, cap, ga, gb));
    if (best <= 1e-9 * diag) return best / diag;
  }
  KdTree tree(b.samples);
  std::vector<std::pair<double, Rigid>> coarse;
  const std::size_t step = std::max<std::size_t>(1, a.samples.size() / 200);
  for (const M3& r : candidates(a, b)) {
    Rigid t{r, a.centroid, b.centroid};
    coarse.emplace_back(mean_sq(a.samples, t, tree, step), t);
  }
  std::sort(coarse.begin(), coarse.end(),
            [](const auto& x, const auto& y) { return x.first < y.first; });
  for (std::size_t k = 0; k < std::min<std::size_t>(3, coarse.size()); ++k) {
    const Rigid t = surface_icp(a, icp(a, b, coarse[k].second, tree, 30), gb, cap, 20);
    best = std::min(best, hausdorff(a, b, t, cap, ga, gb));
  }
  return best / diag;
}

std::string cache_key(const Item& item, const EquivalenceOptions& o) {
  std::string text =
      fmt::format("{} v{}\ntolerance {}\nprefilter {}\nsamples {}\n", kFormat, kVersion,
                  json(o.tolerance).dump(), json(o.prefilter).dump(), o.samples);
  for (int p = 0; p < item.parts_ct; ++p)
    text += p < int(item.assets.meshes.size()) && !item.assets.meshes[p].empty()
                ? sha256_file(item.assets.meshes[p]) + "\n"
                : std::string("missing\n");
  return sha256_hex(text);
}

ItemEquivalence from_json(const json& j, const Item& item) {
  if (j.at("format") != kFormat || j.at("version") != kVersion)
    throw std::runtime_error("not a rar-equivalence v1 file");
  ItemEquivalence e;
  e.item = item.id();
  e.tolerance = j.at("tolerance");
  e.classes.source = "meshes";
  e.classes.complete = j.at("complete");
  e.classes.class_of = j.at("class_of").get<std::vector<int>>();
  for (const auto& t : j.at("mirror_twins")) e.classes.mirror_twins.emplace_back(t[0], t[1]);
  for (const auto& c : j.at("compared"))
    e.compared.push_back(
        {c.at("a"), c.at("b"), c.at("hausdorff"), c.at("mirrored"), c.at("equal"), c.at("mirror")});
  if (int(e.classes.class_of.size()) != item.parts_ct)
    throw std::runtime_error("class_of does not have parts_ct entries");
  e.cached = true;
  return e;
}

}  // namespace

json equivalence_json(const ItemEquivalence& e) {
  json compared = json::array();
  for (const auto& c : e.compared)
    compared.push_back({{"a", c.a},
                        {"b", c.b},
                        {"hausdorff", c.hausdorff},
                        {"mirrored", c.mirrored},
                        {"equal", c.equal},
                        {"mirror", c.mirror}});
  json twins = json::array();
  for (auto [a, b] : e.classes.mirror_twins) twins.push_back({a, b});
  return {{"format", kFormat},
          {"version", kVersion},
          {"item", e.item},
          {"tolerance", e.tolerance},
          {"complete", e.classes.complete},
          {"class_of", e.classes.class_of},
          {"classes", e.classes.groups()},
          {"mirror_twins", twins},
          {"compared", compared}};
}

namespace {

// The cap of the Hausdorff search, as a fraction of the diagonal: a distance beyond it is
// reported as the cap (the pair is far from equal anyway).
constexpr double kCapFraction = 0.05;

PairMatch compare(int ia, int ib, const Part& a, const Part& b, const EquivalenceOptions& o) {
  PairMatch m{ia, ib, kCapFraction, kCapFraction, false, false};
  m.hausdorff = align(a, b, kCapFraction);
  m.equal = m.hausdorff < o.tolerance;
  const Part bm = mirrored(b, o.samples);
  m.mirrored = align(a, bm, kCapFraction);
  m.mirror = !m.equal && m.mirrored < o.tolerance;
  return m;
}

}  // namespace

PairMatch compare_part_meshes(const std::filesystem::path& a, const std::filesystem::path& b,
                              const EquivalenceOptions& o) {
  const Part pa = prepare(load_mesh(a), o.samples), pb = prepare(load_mesh(b), o.samples);
  if (!prefilter(pa, pb, o.prefilter, o.tolerance * std::max(pa.diagonal, pb.diagonal)))
    return PairMatch{0, 1, kCapFraction, kCapFraction, false, false};
  return compare(0, 1, pa, pb, o);
}

ItemEquivalence derive_equivalence(const Item& item, const EquivalenceOptions& o) {
  std::filesystem::path file;
  if (!o.cache_dir.empty()) {
    file = o.cache_dir / "equivalence" / (cache_key(item, o) + ".json");
    std::error_code ec;
    if (std::filesystem::exists(file, ec)) {
      try {
        return from_json(json::parse(read_file(file)), item);
      } catch (const std::exception& e) {
        rar::log::warn("{}: ignoring unreadable equivalence cache {}: {}", item.id(), file.string(),
                       e.what());
      }
    }
  }
  ItemEquivalence e;
  e.item = item.id();
  e.tolerance = o.tolerance;
  std::vector<std::unique_ptr<Part>> parts(item.parts_ct);
  bool complete = true;
  for (int p = 0; p < item.parts_ct; ++p) {
    if (p >= int(item.assets.meshes.size()) || item.assets.meshes[p].empty()) {
      complete = false;
      continue;
    }
    try {
      parts[p] = std::make_unique<Part>(prepare(load_mesh(item.assets.meshes[p]), o.samples));
    } catch (const plugin::LoadError&) {
      throw;
    } catch (const std::exception& ex) {
      throw std::runtime_error(fmt::format("{}: part {}: {}", item.id(), p, ex.what()));
    }
  }
  std::vector<std::pair<int, int>> unions;
  for (int a = 0; a < item.parts_ct; ++a)
    for (int b = a + 1; b < item.parts_ct; ++b) {
      if (!parts[a] || !parts[b]) continue;
      const double abs = o.tolerance * std::max(parts[a]->diagonal, parts[b]->diagonal);
      if (!prefilter(*parts[a], *parts[b], o.prefilter, abs)) continue;
      PairMatch m = compare(a, b, *parts[a], *parts[b], o);
      if (m.equal) unions.emplace_back(a, b);
      if (m.mirror) e.classes.mirror_twins.emplace_back(a, b);
      e.compared.push_back(m);
    }
  const auto twins = e.classes.mirror_twins;
  e.classes = classes_from_unions(item.parts_ct, unions);
  e.classes.mirror_twins = twins;
  e.classes.complete = complete;
  e.classes.source = "meshes";
  if (!file.empty()) write_file_atomic(file, equivalence_json(e).dump() + "\n");
  return e;
}

}  // namespace rar
