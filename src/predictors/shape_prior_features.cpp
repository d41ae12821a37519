// Shape features of parts and part pairs for the shape-prior predictor.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "predictors/shape_prior.hpp"
#include "rar/plugin.hpp"
#include "rar/util.hpp"

namespace rar::shape_prior {
namespace {

using Mat3 = std::array<std::array<double, 3>, 3>;

// Eigenvectors of a symmetric 3x3 matrix by cyclic Jacobi rotations (columns of the result).
Mat3 principal_axes(Mat3 a) {
  Mat3 v{};
  for (int i = 0; i < 3; ++i) v[i][i] = 1;
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = std::abs(a[0][1]) + std::abs(a[0][2]) + std::abs(a[1][2]);
    if (off < 1e-30) break;
    for (int p = 0; p < 2; ++p)
      for (int q = p + 1; q < 3; ++q) {
        if (std::abs(a[p][q]) < 1e-300) continue;
        const double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
        const double t = (theta >= 0 ? 1 : -1) / (std::abs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1 / std::sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < 3; ++k) {  // a <- a * J
          const double akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < 3; ++k) {  // a <- J^T * a
          const double apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
        for (int k = 0; k < 3; ++k) {
          const double vkp = v[k][p], vkq = v[k][q];
          v[k][p] = c * vkp - s * vkq;
          v[k][q] = s * vkp + c * vkq;
        }
      }
  }
  return v;
}

double dot3(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// The direction, within the plane spanned by unit vectors u and v, of the smallest-area
// rectangle around the points (projected on that plane). One side of that rectangle lies
// on an edge of the convex hull, so trying every hull edge is exact.
Vec3 min_area_direction(const std::vector<Vec3>& points, const Vec3& u, const Vec3& v) {
  using P = std::pair<double, double>;
  std::vector<P> q;
  q.reserve(points.size());
  for (const Vec3& p : points) q.emplace_back(dot3(p, u), dot3(p, v));
  std::sort(q.begin(), q.end());
  q.erase(std::unique(q.begin(), q.end()), q.end());
  if (q.size() < 3) return u;
  auto turn = [](const P& o, const P& a, const P& b) {
    return (a.first - o.first) * (b.second - o.second) -
           (a.second - o.second) * (b.first - o.first);
  };
  std::vector<P> hull(2 * q.size());  // Andrew's monotone chain
  std::size_t k = 0;
  for (std::size_t i = 0; i < q.size(); ++i) {
    while (k >= 2 && turn(hull[k - 2], hull[k - 1], q[i]) <= 0) --k;
    hull[k++] = q[i];
  }
  for (std::size_t i = q.size() - 1, lower = k + 1; i-- > 0;) {
    while (k >= lower && turn(hull[k - 2], hull[k - 1], q[i]) <= 0) --k;
    hull[k++] = q[i];
  }
  hull.resize(k - 1);
  double best_area = INFINITY, best_c = 1, best_s = 0;
  for (std::size_t i = 0; i < hull.size(); ++i) {
    const P& a = hull[i];
    const P& b = hull[(i + 1) % hull.size()];
    const double len = std::hypot(b.first - a.first, b.second - a.second);
    if (len == 0) continue;
    const double c = (b.first - a.first) / len, s = (b.second - a.second) / len;
    double lo0 = INFINITY, hi0 = -INFINITY, lo1 = INFINITY, hi1 = -INFINITY;
    for (const P& h : hull) {
      const double x = c * h.first + s * h.second, y = -s * h.first + c * h.second;
      lo0 = std::min(lo0, x), hi0 = std::max(hi0, x), lo1 = std::min(lo1, y),
      hi1 = std::max(hi1, y);
    }
    const double area = (hi0 - lo0) * (hi1 - lo1);
    if (area < best_area) best_area = area, best_c = c, best_s = s;
  }
  return {best_c * u[0] + best_s * v[0], best_c * u[1] + best_s * v[1],
          best_c * u[2] + best_s * v[2]};
}

bool close(double x, double y, double rel) {
  return std::abs(x - y) <= rel * std::max(std::abs(x), std::abs(y));
}

// Lengths below a tenth of a millimetre are noise; the floor keeps logarithms finite.
constexpr double kMinLength = 1e-4;

}  // namespace

PartShape describe_part(const TriangleMesh& mesh) {
  PartShape s;
  s.present = true;
  s.area = mesh.surface_area();
  s.volume = mesh.volume();
  // Second moments of the surface (area-weighted), so that vertex density does not tilt
  // the axes: for a triangle of area A with vertices a, b, c and centroid g,
  // integral of x x^T dA = A/12 (a a^T + b b^T + c c^T + 9 g g^T).
  double total = 0;
  Vec3 first{0, 0, 0};
  Mat3 second{};
  for (const auto& t : mesh.triangles) {
    const Vec3 &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    const Vec3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const Vec3 n{u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
    const double area = 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (area == 0) continue;
    const Vec3 g{(a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3, (a[2] + b[2] + c[2]) / 3};
    total += area;
    for (int i = 0; i < 3; ++i) {
      first[i] += area * g[i];
      for (int j = 0; j < 3; ++j)
        second[i][j] += area / 12 * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j] + 9 * g[i] * g[j]);
    }
  }
  std::array<Vec3, 3> axes{Vec3{1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}};
  if (total > 0) {
    Mat3 cov{};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        cov[i][j] = second[i][j] / total - (first[i] / total) * (first[j] / total);
    const Mat3 v = principal_axes(cov);
    std::array<std::pair<double, Vec3>, 3> by_spread;
    for (int k = 0; k < 3; ++k) {
      const Vec3 axis{v[0][k], v[1][k], v[2][k]};
      by_spread[k] = {dot3(axis, {cov[0][0] * axis[0] + cov[0][1] * axis[1] + cov[0][2] * axis[2],
                                  cov[1][0] * axis[0] + cov[1][1] * axis[1] + cov[1][2] * axis[2],
                                  cov[2][0] * axis[0] + cov[2][1] * axis[1] + cov[2][2] * axis[2]}),
                      axis};
    }
    std::sort(by_spread.begin(), by_spread.end(),
              [](const auto& a, const auto& b) { return a.first > b.first; });
    for (int k = 0; k < 3; ++k) axes[k] = by_spread[k].second;
    // Where two spreads (nearly) tie, as for a square leg or a round one, the principal axes
    // in their plane are arbitrary and so would be the extents; there the box is turned to
    // the smallest-area rectangle instead, which depends on the shape alone.
    for (int k = 0; k < 2; ++k)
      if (close(by_spread[k].first, by_spread[k + 1].first, 0.05)) {
        const Vec3 u = min_area_direction(mesh.vertices, axes[k], axes[k + 1]);
        const Vec3 other = axes[k == 0 ? 2 : 0];  // the axis off the plane
        axes[k] = u;
        axes[k + 1] = {other[1] * u[2] - other[2] * u[1], other[2] * u[0] - other[0] * u[2],
                       other[0] * u[1] - other[1] * u[0]};
        break;
      }
  }
  for (int k = 0; k < 3; ++k) {
    double lo = INFINITY, hi = -INFINITY;
    for (const Vec3& v : mesh.vertices) {
      const double x = dot3(v, axes[k]);
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
    s.extents[k] = mesh.vertices.empty() ? 0 : hi - lo;
  }
  std::sort(s.extents.begin(), s.extents.end(), std::greater<>());
  return s;
}

std::vector<PartShape> describe_item(const Item& item, unsigned workers) {
  std::vector<PartShape> parts(item.parts_ct);
  parallel_for(parts.size(), workers, [&](std::size_t p) {
    const bool missing = p >= item.assets.meshes.size() || item.assets.meshes[p].empty() ||
                         std::count(item.assets.missing_parts.begin(),
                                    item.assets.missing_parts.end(), static_cast<int>(p)) > 0;
    if (missing) return;
    try {
      parts[p] = describe_part(load_mesh(item.assets.meshes[p]));
    } catch (const plugin::LoadError&) {
      throw;  // no mesh reader: a setup problem, not this item's
    } catch (const std::exception& e) {
      throw std::runtime_error(item.id() + ": part " + std::to_string(p) + ": " + e.what());
    }
  });
  return parts;
}

bool same_shape(const PartShape& a, const PartShape& b) {
  constexpr double kTolerance = 0.03;
  if (!a.present || !b.present) return false;
  for (int k = 0; k < 3; ++k)
    if (!close(std::max(a.extents[k], kMinLength), std::max(b.extents[k], kMinLength), kTolerance))
      return false;
  return close(a.area, b.area, kTolerance);
}

const std::vector<std::string>& feature_names() {
  static const std::vector<std::string> names = [] {
    const std::vector<std::string> part{"log_rel_length", "log_rel_width", "log_rel_thickness",
                                        "log_length_m",   "width_ratio",   "thickness_ratio",
                                        "box_fill",       "log_rel_area",  "log_copies"};
    std::vector<std::string> n;
    for (const auto& f : part) n.push_back("sum_" + f);
    for (const auto& f : part) n.push_back("absdiff_" + f);
    n.push_back("same_shape");
    n.push_back("log_parts_ct");
    return n;
  }();
  return names;
}

std::vector<double> pair_features(const std::vector<PartShape>& parts, int a, int b) {
  if (!parts.at(a).present || !parts.at(b).present)
    throw std::invalid_argument("pair_features: both parts need a mesh");
  // Sizes are relative to the item's longest part, so that a small stool and a large
  // wardrobe share one scale; the absolute length is kept as one feature beside them.
  double longest = kMinLength;
  for (const auto& p : parts)
    if (p.present) longest = std::max(longest, p.extents[0]);
  auto part_features = [&](int i) {
    const PartShape& s = parts[i];
    const double l = std::max(s.extents[0], kMinLength), w = std::max(s.extents[1], kMinLength),
                 t = std::max(s.extents[2], kMinLength);
    int copies = 0;
    for (const auto& other : parts) copies += same_shape(s, other) ? 1 : 0;
    return std::array<double, 9>{
        std::log(l / longest),
        std::log(w / longest),
        std::log(t / longest),
        std::log(l),
        w / l,
        t / l,
        std::clamp(s.volume / (l * w * t), 0.0, 1.5),
        std::log(std::max(s.area, kMinLength * kMinLength) / (longest * longest)),
        std::log(static_cast<double>(std::max(copies, 1)))};
  };
  const auto fa = part_features(a), fb = part_features(b);
  std::vector<double> x;
  x.reserve(feature_names().size());
  for (std::size_t k = 0; k < fa.size(); ++k) x.push_back(fa[k] + fb[k]);
  for (std::size_t k = 0; k < fa.size(); ++k) x.push_back(std::abs(fa[k] - fb[k]));
  x.push_back(same_shape(parts[a], parts[b]) ? 1.0 : 0.0);
  x.push_back(std::log(static_cast<double>(parts.size())));
  return x;
}

ItemPairs item_pairs(const Item& item, const std::vector<PartShape>& parts) {
  ItemPairs ip;
  for (int i = 0; i < item.parts_ct; ++i)
    for (int j = i + 1; j < item.parts_ct; ++j)
      if (parts[i].present && parts[j].present) {
        ip.pairs.emplace_back(i, j);
        ip.features.push_back(pair_features(parts, i, j));
      }
  return ip;
}

}  // namespace rar::shape_prior
