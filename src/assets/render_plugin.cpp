// The entry of librar_render.so: its table (render_plugin.hpp) over the overview drawing
// (overview_draw.cpp) and the simulator's canvas (src/sim/scene_draw.cpp).
#include "assets/render_plugin.hpp"

#include "sim/scene_canvas.hpp"

namespace rar {
namespace {
const RenderPlugin kTable{
    {RenderPlugin::kAbi, sizeof(RenderPlugin)}, draw_parts_overview, sim::make_scene_canvas};
}  // namespace
}  // namespace rar

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_render_plugin() {
  return &rar::kTable.header;
}
