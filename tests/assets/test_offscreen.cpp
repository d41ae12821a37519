// The OSMesa context on its own: it clears, rasterizes, and reads back right side up.
#include <GL/gl.h>
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "assets/mat_image.hpp"
#include "assets/offscreen_context.hpp"

namespace rar {
namespace {

TEST(OffscreenContext, ClearsDrawsAndReadsBackTopRowFirst) {
  OffscreenContext gl(64, 32);
  EXPECT_EQ(gl.width(), 64);
  EXPECT_EQ(gl.height(), 32);
  gl.make_current();
  glClearColor(1, 0, 0, 1);  // red
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glMatrixMode(GL_PROJECTION);
  glLoadIdentity();
  glOrtho(0, 64, 0, 32, -1, 1);  // GL's y grows upwards
  glMatrixMode(GL_MODELVIEW);
  glLoadIdentity();
  glColor3f(0, 0, 1);  // a blue quad over the upper half
  glBegin(GL_QUADS);
  glVertex2f(0, 16);
  glVertex2f(64, 16);
  glVertex2f(64, 32);
  glVertex2f(0, 32);
  glEnd();

  const cv::Mat bgr = gl.read_bgr();
  ASSERT_EQ(bgr.type(), CV_8UC3);
  ASSERT_EQ(bgr.rows, 32);
  ASSERT_EQ(bgr.cols, 64);
  EXPECT_EQ(bgr.at<cv::Vec3b>(2, 10), cv::Vec3b(255, 0, 0));   // top row: blue (BGR)
  EXPECT_EQ(bgr.at<cv::Vec3b>(29, 10), cv::Vec3b(0, 0, 255));  // bottom: red

  const std::vector<std::uint8_t> rgba = gl.read_rgba();
  ASSERT_EQ(rgba.size(), 64u * 32 * 4);
  EXPECT_EQ(rgba[2 * 64 * 4 + 2], 255);   // top row blue channel
  EXPECT_EQ(rgba[29 * 64 * 4 + 0], 255);  // bottom row red channel

  const std::string png = gl.read_png();
  const cv::Mat decoded = rar::bgr_mat_of(rar::decode_image(png, "read_png()"));
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(cv::norm(decoded, bgr, cv::NORM_INF), 0);
}

TEST(OffscreenContext, TwoContextsKeepTheirOwnPixels) {
  OffscreenContext a(16, 16), b(16, 16);
  a.make_current();
  glClearColor(0, 1, 0, 1);
  glClear(GL_COLOR_BUFFER_BIT);
  b.make_current();
  glClearColor(0, 0, 1, 1);
  glClear(GL_COLOR_BUFFER_BIT);
  a.make_current();
  EXPECT_EQ(a.read_bgr().at<cv::Vec3b>(8, 8), cv::Vec3b(0, 255, 0));
  b.make_current();
  EXPECT_EQ(b.read_bgr().at<cv::Vec3b>(8, 8), cv::Vec3b(255, 0, 0));
}

TEST(OffscreenContext, RejectsBadSizes) {
  EXPECT_THROW(OffscreenContext(0, 10), std::invalid_argument);
  EXPECT_THROW(OffscreenContext(100000, 100000), std::runtime_error);
}

}  // namespace
}  // namespace rar
