// Offscreen OpenGL for the drawing code in librar_render.so (overview_draw.cpp,
// src/sim/scene_draw.cpp). Private to the plugin, which links OSMesa and OpenCV.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace rar {

// A W x H RGBA software OpenGL context (OSMesa: no display, no GPU) with a 24-bit depth
// buffer. It offers the compatibility profile, so classic fixed-function GL 1.x works.
// A context is current on one thread at a time; make_current() binds it to the calling
// thread. Include <GL/gl.h> in the .cpp that issues GL calls.
class OffscreenContext {
 public:
  // Throws std::runtime_error when OSMesa cannot create the context.
  OffscreenContext(int width, int height);
  ~OffscreenContext();
  OffscreenContext(const OffscreenContext&) = delete;
  OffscreenContext& operator=(const OffscreenContext&) = delete;

  int width() const;
  int height() const;
  void make_current();  // throws std::runtime_error on failure

  // The framebuffer after glFinish(), top row first (GL's rows are flipped here).
  std::vector<std::uint8_t> read_rgba() const;  // width * height * 4 bytes
  cv::Mat read_bgr() const;                     // CV_8UC3, for OpenCV processing
  std::string read_png() const;                 // PNG file bytes

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rar
