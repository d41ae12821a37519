// Mesh arithmetic here; reading OBJ files is assimp's work, in the plugin librar_mesh_io.so
// (assimp_mesh.cpp), loaded by the first load_mesh call.
#include "rar/mesh.hpp"

#include <cmath>

#include "mesh/mesh_plugin.hpp"

namespace rar {
namespace {

Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

}  // namespace

double TriangleMesh::surface_area() const {
  double area = 0;
  for (const auto& t : triangles) {
    Vec3 c = cross(sub(vertices[t[1]], vertices[t[0]]), sub(vertices[t[2]], vertices[t[0]]));
    area += 0.5 * std::sqrt(dot(c, c));
  }
  return area;
}

double TriangleMesh::volume() const {
  double v6 = 0;
  for (const auto& t : triangles) v6 += dot(vertices[t[0]], cross(vertices[t[1]], vertices[t[2]]));
  return std::abs(v6) / 6.0;
}

TriangleMesh load_mesh(const std::filesystem::path& path) {
  static const MeshPlugin& plugin =
      plugin::load<MeshPlugin>(kMeshPluginFile, kMeshPluginEntry, "reading part meshes (OBJ)");
  return plugin.load_mesh(path);
}

}  // namespace rar
