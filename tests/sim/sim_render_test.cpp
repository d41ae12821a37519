// Screenshots: the cubes show in their colours, frames and the contact sheet are written,
// and rendering leaves the physics alone.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "assets/mat_image.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar::sim {
namespace {

cv::Mat decode(const std::string& png) {
  return rar::bgr_mat_of(rar::decode_image(png, "render_png()"));
}

int pixels_near(const cv::Mat& bgr, Rgb c, int tol = 6) {
  int n = 0;
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      const auto p = bgr.at<cv::Vec3b>(y, x);
      if (std::abs(p[2] - c.r) <= tol && std::abs(p[1] - c.g) <= tol && std::abs(p[0] - c.b) <= tol)
        ++n;
    }
  return n;
}

TEST(PartColour, EvenlySpacedDistinctHues) {
  const int n = 6;
  EXPECT_EQ(part_colour(0, n).r, 242);  // hue 0: red, V 0.95
  EXPECT_EQ(part_colour(0, n).b, 61);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const Rgb a = part_colour(i, n), b = part_colour(j, n);
      EXPECT_GT(std::abs(a.r - b.r) + std::abs(a.g - b.g) + std::abs(a.b - b.b), 100) << i << j;
    }
}

TEST(SceneRenderer, EveryCubeShowsInItsColour) {
  WorldConfig c;
  c.parts = 5;
  World world(c);
  SceneRenderer renderer(640, 640);
  const cv::Mat img = decode(renderer.render_png(world, "test"));
  ASSERT_EQ(img.cols, 640);
  ASSERT_EQ(img.rows, 640);
  // Each cube's screen-space tag is filled with its exact colour.
  for (int i = 0; i < c.parts; ++i)
    EXPECT_GT(pixels_near(img, part_colour(i, c.parts), 2), 30) << "part " << i;
  // A colour no cube has is absent.
  EXPECT_LT(pixels_near(img, Rgb{1, 2, 250}, 2), 5);
}

TEST(FrameRecorder, WritesFramesAndContactSheetWithoutChangingTheEpisode) {
  rar::test::TempDir tmp;
  Item item;
  item.category = "Toy";
  item.name = "pair";
  item.parts_ct = 2;
  item.connections = {{0, 1}};
  const Plan plan = ground_truth_plan(item);
  FrameRecorder rec(tmp.path() / "frames", 320, 320);
  const Episode with = run_plan(item, plan, EpisodeConfig{}, &rec);
  const Episode without = run_plan(item, plan, EpisodeConfig{});
  EXPECT_EQ(episode_log_json(with), episode_log_json(without));
  EXPECT_EQ(with.outcome, "success");
  // start + per step (navigate, pick, navigate, place) + end
  EXPECT_EQ(rec.frames_written(), 2 + 4 * 2);
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "frames" / "frame-00009.png"));
  rec.write_contact_sheet(tmp.path() / "sheet.png");
  const cv::Mat sheet = rar::bgr_mat_of(rar::read_image(tmp.path() / "sheet.png"));
  // Key frames: start, 2 picks, 2 places, end = 6 -> 3 x 2 tiles of 160 px.
  EXPECT_EQ(sheet.cols, 3 * 160);
  EXPECT_EQ(sheet.rows, 2 * 160);
}

}  // namespace
}  // namespace rar::sim
