// Part meshes: one Wavefront OBJ per part, loaded with assimp into a plain triangle mesh.
// The IKEA-Manual meshes stand in their assembled pose, in metres, in one frame per item,
// so vertex positions are kept exactly as stored (no centring, no scaling here).
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

namespace rar {

using Vec3 = std::array<double, 3>;

struct Bounds {
  Vec3 min{0, 0, 0}, max{0, 0, 0};
  Vec3 size() const { return {max[0] - min[0], max[1] - min[1], max[2] - min[2]}; }
  Vec3 center() const {
    return {(max[0] + min[0]) / 2, (max[1] + min[1]) / 2, (max[2] + min[2]) / 2};
  }
};

struct TriangleMesh {
  std::vector<Vec3> vertices;
  std::vector<std::array<int, 3>> triangles;  // indices into vertices
  Bounds bounds;
  double surface_area() const;
  double volume() const;  // signed-volume sum, absolute value; exact for closed meshes
};

// Loads an OBJ (all of its meshes merged, triangulated, identical vertices joined).
// Throws std::runtime_error naming the file on a missing, unreadable or empty mesh, or one
// with non-finite coordinates or faces that index outside the vertex list. assimp does the
// reading, in the plugin librar_mesh_io.so, loaded by the first call (include/rar/plugin.hpp;
// a missing plugin is a std::runtime_error naming the command and the paths tried).
TriangleMesh load_mesh(const std::filesystem::path& path);

}  // namespace rar
