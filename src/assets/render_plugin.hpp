// The table of librar_render.so, the plugin that draws with OSMesa (and its LLVM) and
// OpenCV: the parts overviews of this stage and the simulator's frames (src/sim). Holding
// them in a plugin keeps them out of every command that draws nothing. Private to the
// assets and sim stages; both sides are built from this tree together.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "rar/assets.hpp"
#include "rar/mesh.hpp"
#include "rar/plugin.hpp"

namespace rar {
namespace sim {
class SceneCanvas;  // src/sim/scene_canvas.hpp
}

// The overview picture of one item, as the plugin drew it.
struct OverviewDrawing {
  std::string png;               // the PNG file's bytes
  std::vector<int> empty_parts;  // meshes with no drawable triangle, drawn as placeholders
};

struct RenderPlugin {
  static constexpr int kAbi = 1;
  plugin::PluginHeader header;
  // The overview with `layout` (overview_layout of meshes.size() parts): one tile per mesh,
  // a placeholder tile where a mesh is null. Throws std::runtime_error when no GL context
  // can be made or the PNG cannot be encoded.
  OverviewDrawing (*draw_parts_overview)(const std::vector<const TriangleMesh*>& meshes,
                                         const OverviewLayout& layout,
                                         const OverviewOptions& options);
  // An OSMesa canvas of width x height for the simulator's scene (throws when no GL
  // context can be made).
  std::unique_ptr<sim::SceneCanvas> (*make_scene_canvas)(int width, int height);
};

// Loads librar_render.so once per process; `purpose` names the work in the error when it
// cannot ("rendering parts overviews").
const RenderPlugin& render_plugin(std::string_view purpose);

// The plugin's implementation (overview_draw.cpp), reached through RenderPlugin.
OverviewDrawing draw_parts_overview(const std::vector<const TriangleMesh*>& meshes,
                                    const OverviewLayout& layout, const OverviewOptions& options);

inline constexpr const char* kRenderPluginFile = "librar_render.so";
inline constexpr const char* kRenderPluginEntry = "rar_render_plugin";

}  // namespace rar
