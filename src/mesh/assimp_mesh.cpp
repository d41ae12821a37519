// librar_mesh_io.so: part meshes read with assimp (see mesh_plugin.hpp).
#include <assimp/postprocess.h>
#include <assimp/scene.h>

#include <assimp/Importer.hpp>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "mesh/mesh_plugin.hpp"

namespace rar {
namespace {

std::runtime_error mesh_error(const std::filesystem::path& p, const std::string& why) {
  return std::runtime_error(p.string() + ": " + why);
}

TriangleMesh load_with_assimp(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw mesh_error(path, "mesh file not found");
  // No DefaultLogger is created, so assimp stays silent about the absent .mtl files.
  Assimp::Importer importer;
  // Keep normals and UVs out: only positions matter, and skipping them keeps loading fast.
  importer.SetPropertyInteger(AI_CONFIG_PP_RVC_FLAGS, aiComponent_NORMALS | aiComponent_TEXCOORDS |
                                                          aiComponent_COLORS |
                                                          aiComponent_MATERIALS);
  const aiScene* scene =
      importer.ReadFile(path.string(), aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                                           aiProcess_RemoveComponent | aiProcess_SortByPType);
  if (!scene) throw mesh_error(path, std::string("cannot be read: ") + importer.GetErrorString());
  TriangleMesh mesh;
  constexpr double inf = std::numeric_limits<double>::infinity();
  mesh.bounds.min = {inf, inf, inf};
  mesh.bounds.max = {-inf, -inf, -inf};
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh* am = scene->mMeshes[m];
    if (!(am->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
    const int base = static_cast<int>(mesh.vertices.size());
    for (unsigned v = 0; v < am->mNumVertices; ++v) {
      const aiVector3D& p = am->mVertices[v];
      Vec3 q{p.x, p.y, p.z};
      for (int a = 0; a < 3; ++a) {
        if (!std::isfinite(q[a])) throw mesh_error(path, "non-finite vertex coordinate");
        mesh.bounds.min[a] = std::min(mesh.bounds.min[a], q[a]);
        mesh.bounds.max[a] = std::max(mesh.bounds.max[a], q[a]);
      }
      mesh.vertices.push_back(q);
    }
    for (unsigned f = 0; f < am->mNumFaces; ++f) {
      const aiFace& face = am->mFaces[f];
      if (face.mNumIndices != 3) continue;
      std::array<int, 3> t{};
      for (int k = 0; k < 3; ++k) {
        if (face.mIndices[k] >= am->mNumVertices) throw mesh_error(path, "face index out of range");
        t[k] = base + static_cast<int>(face.mIndices[k]);
      }
      mesh.triangles.push_back(t);
    }
  }
  if (mesh.triangles.empty()) throw mesh_error(path, "no triangles");
  return mesh;
}

const MeshPlugin kTable{{MeshPlugin::kAbi, sizeof(MeshPlugin)}, load_with_assimp};

}  // namespace
}  // namespace rar

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_mesh_io_plugin() {
  return &rar::kTable.header;
}
