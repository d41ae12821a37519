// The bridge between OpenCV's drawing and the image stage's codecs, for the plugins that still
// draw with OpenCV (librar_pdf.so, librar_render.so) and the tests that inspect their images
// with it: a cv::Mat is BGR(A), rar::Image RGB(A).
#pragma once

#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>

#include "rar/image.hpp"

namespace rar {

// An 8-bit grey, BGR or BGRA cv::Mat (any row stride) as an RGB(A) rar::Image.
inline Image image_of_mat(const cv::Mat& m) {
  if (m.depth() != CV_8U || m.channels() == 2 || m.channels() > 4 || m.empty())
    throw std::invalid_argument(
        "image_of_mat: an 8-bit grey, BGR or BGRA image is needed, got type " +
        std::to_string(m.type()));
  Image image;
  image.width = m.cols;
  image.height = m.rows;
  image.channels = m.channels();
  image.data.resize(static_cast<std::size_t>(m.cols) * m.rows * m.channels());
  const int ch = m.channels();
  for (int y = 0; y < m.rows; ++y) {
    const std::uint8_t* src = m.ptr<std::uint8_t>(y);
    std::uint8_t* dst = image.data.data() + static_cast<std::size_t>(y) * m.cols * ch;
    for (int x = 0; x < m.cols; ++x, src += ch, dst += ch) {
      dst[0] = src[ch >= 3 ? 2 : 0];
      if (ch >= 3) {
        dst[1] = src[1];
        dst[2] = src[0];
      }
      if (ch == 4) dst[3] = src[3];
    }
  }
  return image;
}

// An image read by the image stage as the 8-bit BGR cv::Mat that cv::imread(IMREAD_COLOR)
// used to give (to_rgb8 first: 16-bit scaled, grey expanded, alpha composited on white).
inline cv::Mat bgr_mat_of(const Image& image) {
  const Image rgb = to_rgb8(image);
  cv::Mat bgr(rgb.height, rgb.width, CV_8UC3);
  for (int y = 0; y < rgb.height; ++y) {
    const std::uint8_t* src = rgb.data.data() + static_cast<std::size_t>(y) * rgb.width * 3;
    std::uint8_t* dst = bgr.ptr<std::uint8_t>(y);
    for (int x = 0; x < rgb.width; ++x, src += 3, dst += 3) {
      dst[0] = src[2];
      dst[1] = src[1];
      dst[2] = src[0];
    }
  }
  return bgr;
}

}  // namespace rar
