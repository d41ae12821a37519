// Screenshots of the simulation, the stage's side: a World becomes a SceneView and is drawn
// by the canvas of librar_render.so (scene_draw.cpp: OSMesa, OpenCV), loaded by the first
// SceneRenderer or FrameRecorder, so an episode without frames never loads it.
#include <cstdio>

#include "assets/render_plugin.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "sim/scene_canvas.hpp"

namespace rar::sim {

SceneView scene_view(const World& world) { return {world.config(), world.parts(), world.boxes()}; }

struct SceneRenderer::Impl {
  std::unique_ptr<SceneCanvas> canvas;
  Impl(int w, int h)
      : canvas(render_plugin("rendering simulator frames").make_scene_canvas(w, h)) {}
};

SceneRenderer::SceneRenderer(int width, int height)
    : impl_(std::make_unique<Impl>(width, height)) {}
SceneRenderer::~SceneRenderer() = default;

std::string SceneRenderer::render_png(const World& world, const std::string& caption) {
  impl_->canvas->draw(scene_view(world), caption);
  return impl_->canvas->png();
}

struct FrameRecorder::Impl {
  std::filesystem::path dir;
  SceneRenderer renderer;
  int written = 0;

  Impl(std::filesystem::path d, int w, int h) : dir(std::move(d)), renderer(w, h) {}
};

FrameRecorder::FrameRecorder(std::filesystem::path dir, int width, int height)
    : impl_(std::make_unique<Impl>(std::move(dir), width, height)) {}
FrameRecorder::~FrameRecorder() = default;

void FrameRecorder::on_frame(const World& world, const std::string& label, bool key) {
  auto& m = *impl_;
  if (m.dir.empty() && !key) return;
  const std::string caption =
      label + "   t = " + std::to_string(static_cast<int>(world.time())) + " s";
  SceneCanvas& canvas = *m.renderer.impl_->canvas;
  canvas.draw(scene_view(world), caption);
  if (!m.dir.empty()) {
    char name[32];
    std::snprintf(name, sizeof name, "frame-%05d.png", m.written);
    write_file_atomic(m.dir / name, canvas.png());
    ++m.written;
  }
  if (key) canvas.keep_key_frame();
}

int FrameRecorder::frames_written() const { return impl_->written; }

void FrameRecorder::write_contact_sheet(const std::filesystem::path& png, int max_tiles) const {
  write_file_atomic(png, impl_->renderer.impl_->canvas->contact_sheet_png(max_tiles));
}

}  // namespace rar::sim
