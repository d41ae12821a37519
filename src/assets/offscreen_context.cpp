// OffscreenContext over OSMesa (in librar_render.so): Mesa's software rasterizer renders
// into a buffer we own.
#include "assets/offscreen_context.hpp"

#include <GL/osmesa.h>

#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "assets/mat_image.hpp"

namespace rar {
namespace {

// Unbinds the context when it is current on this thread, then destroys it.
struct ContextDeleter {
  void operator()(OSMesaContext ctx) const {
    if (OSMesaGetCurrentContext() == ctx) OSMesaMakeCurrent(nullptr, nullptr, 0, 0, 0);
    OSMesaDestroyContext(ctx);
  }
};
using ContextPtr = std::unique_ptr<std::remove_pointer_t<OSMesaContext>, ContextDeleter>;

}  // namespace

// Owns the context from its creation: a constructor that throws after it (too large a size,
// make_current failing) destroys it with impl_.
struct OffscreenContext::Impl {
  ContextPtr ctx;
  int width = 0, height = 0;
  std::vector<std::uint8_t> buffer;  // RGBA, bottom row first (OSMesa's default Y-up)
};

OffscreenContext::OffscreenContext(int width, int height) : impl_(std::make_unique<Impl>()) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("OffscreenContext: size must be positive, got " +
                                std::to_string(width) + "x" + std::to_string(height));
  const int attribs[] = {
      OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24, OSMESA_PROFILE, OSMESA_COMPAT_PROFILE, 0};
  impl_->ctx.reset(OSMesaCreateContextAttribs(attribs, nullptr));
  if (!impl_->ctx) throw std::runtime_error("OSMesa cannot create an RGBA context");
  // Ask the driver for its limit on a 1x1 buffer before allocating the real one.
  std::uint8_t probe[4];
  GLint max_dims[2] = {0, 0};
  if (OSMesaMakeCurrent(impl_->ctx.get(), probe, GL_UNSIGNED_BYTE, 1, 1))
    glGetIntegerv(GL_MAX_VIEWPORT_DIMS, max_dims);
  if (width > max_dims[0] || height > max_dims[1])
    throw std::runtime_error("OffscreenContext: " + std::to_string(width) + "x" +
                             std::to_string(height) + " exceeds OSMesa's maximum " +
                             std::to_string(max_dims[0]) + "x" + std::to_string(max_dims[1]));
  impl_->width = width;
  impl_->height = height;
  impl_->buffer.assign(static_cast<std::size_t>(width) * height * 4, 0);
  make_current();
  glViewport(0, 0, width, height);
}

OffscreenContext::~OffscreenContext() = default;

int OffscreenContext::width() const { return impl_->width; }
int OffscreenContext::height() const { return impl_->height; }

void OffscreenContext::make_current() {
  if (!OSMesaMakeCurrent(impl_->ctx.get(), impl_->buffer.data(), GL_UNSIGNED_BYTE, impl_->width,
                         impl_->height))
    throw std::runtime_error("OSMesaMakeCurrent failed");
}

std::vector<std::uint8_t> OffscreenContext::read_rgba() const {
  glFinish();
  const std::size_t row = static_cast<std::size_t>(impl_->width) * 4;
  std::vector<std::uint8_t> out(impl_->buffer.size());
  for (int y = 0; y < impl_->height; ++y)
    std::copy_n(impl_->buffer.data() + (impl_->height - 1 - y) * row, row, out.data() + y * row);
  return out;
}

cv::Mat OffscreenContext::read_bgr() const {
  glFinish();
  const cv::Mat rgba(impl_->height, impl_->width, CV_8UC4, impl_->buffer.data());
  cv::Mat flipped, bgr;
  cv::flip(rgba, flipped, 0);
  cv::cvtColor(flipped, bgr, cv::COLOR_RGBA2BGR);
  return bgr;
}

std::string OffscreenContext::read_png() const { return encode_png(image_of_mat(read_bgr()), 1); }

}  // namespace rar
