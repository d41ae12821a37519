// The table of librar_mesh_io.so, the plugin that reads part meshes with assimp (and holds
// assimp, so that only the commands that read meshes map it). Private to the mesh stage.
#pragma once

#include <filesystem>

#include "rar/mesh.hpp"
#include "rar/plugin.hpp"

namespace rar {

struct MeshPlugin {
  static constexpr int kAbi = 1;
  plugin::PluginHeader header;
  // rar::load_mesh's work, with its contract (rar/mesh.hpp): throws std::runtime_error
  // naming the file.
  TriangleMesh (*load_mesh)(const std::filesystem::path& path);
};

inline constexpr const char* kMeshPluginFile = "librar_mesh_io.so";
inline constexpr const char* kMeshPluginEntry = "rar_mesh_io_plugin";

}  // namespace rar
