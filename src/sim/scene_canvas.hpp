// The simulator's drawing surface, implemented in librar_render.so (scene_draw.cpp) and
// made through the plugin's table (src/assets/render_plugin.hpp); private to the sim stage.
// The plugin links OSMesa and OpenCV but not Bullet, so it draws a SceneView (what there is
// to see, copied out of the World) rather than the World.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "rar/sim.hpp"

namespace rar::sim {

struct SceneView {
  WorldConfig config;
  int parts = 0;
  std::vector<World::BoxView> boxes;
};
SceneView scene_view(const World& world);  // render.cpp

class SceneCanvas {
 public:
  virtual ~SceneCanvas() = default;
  // Draws the scene with `caption` (empty: none); the result is the current picture.
  virtual void draw(const SceneView& scene, const std::string& caption) = 0;
  virtual std::string png() const = 0;  // the current picture as PNG file bytes
  virtual void keep_key_frame() = 0;    // keeps a half-size thumbnail of the current picture
  // A grid of at most max_tiles kept thumbnails, evenly chosen, first and last always kept.
  // Throws std::runtime_error when no key frame was kept.
  virtual std::string contact_sheet_png(int max_tiles) const = 0;
};

// The plugin's implementation (scene_draw.cpp), reached through RenderPlugin.
std::unique_ptr<SceneCanvas> make_scene_canvas(int width, int height);

}  // namespace rar::sim
