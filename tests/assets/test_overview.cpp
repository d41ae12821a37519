// Parts overviews of real items: tiles drawn, distinct and labelled; placeholders for
// missing or corrupt meshes; identical bytes on a re-render; the cache on a second call.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "assets/mat_image.hpp"
#include "assets_support.hpp"
#include "rar/assets.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::real_item;
using test::TempDir;

cv::Mat drawing(const cv::Mat& img, const OverviewLayout::Tile& t) {
  return img(cv::Rect(t.x, t.y, t.draw_size, t.draw_size));
}
cv::Mat label_strip(const cv::Mat& img, const OverviewLayout::Tile& t) {
  return img(cv::Rect(t.x, t.label_y, t.draw_size, t.label_h));
}
// Share of pixels darker than `below` (white is the background).
double ink_share(const cv::Mat& bgr, int below = 200) {
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  return static_cast<double>(cv::countNonZero(gray < below)) / gray.total();
}
bool same_pixels(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF) == 0; }

TEST(OverviewLayout, GridAdaptsToThePartCount) {
  for (int n : {2, 3, 4, 5, 9, 10, 19, 25}) {
    const OverviewLayout l = overview_layout(n);
    EXPECT_GE(l.columns * l.rows, n);
    EXPECT_LT((l.rows - 1) * l.columns, n) << "an empty row for n=" << n;
    EXPECT_LE(l.columns - l.rows, 1) << "not near square for n=" << n;
    ASSERT_EQ(static_cast<int>(l.tiles.size()), n);
    for (const auto& t : l.tiles) {
      EXPECT_LE(t.x + t.draw_size, l.width);
      EXPECT_LE(t.label_y + t.label_h, l.height);
    }
  }
}

TEST(PartsOverview, TilesAreDrawnDistinctAndLabelled) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  const Item& item = real_item(root, "Chair/applaro");
  ASSERT_TRUE(item.assets.missing_parts.empty());
  const PartsOverview ov = render_parts_overview(item, work.path());
  EXPECT_FALSE(ov.cached);
  EXPECT_TRUE(ov.warnings.empty()) << ov.warnings.front();
  EXPECT_TRUE(ov.placeholder_parts.empty());
  const cv::Mat img = rar::bgr_mat_of(rar::read_image(ov.image));
  ASSERT_FALSE(img.empty()) << ov.image;
  const OverviewLayout layout = overview_layout(item.parts_ct);
  ASSERT_EQ(img.cols, layout.width);
  ASSERT_EQ(img.rows, layout.height);

  std::set<std::string> drawings;
  for (int i = 0; i < item.parts_ct; ++i) {
    SCOPED_TRACE("part_" + std::to_string(i));
    const auto& t = layout.tiles[i];
    // A fitted part covers a good share of its tile but is not a filled square.
    const double ink = ink_share(drawing(img, t), 250);
    EXPECT_GT(ink, 0.03);
    EXPECT_LT(ink, 0.95);
    // Shaded, not flat: the drawing holds several grey levels besides white and outline.
    cv::Mat gray, hist;
    cv::cvtColor(drawing(img, t), gray, cv::COLOR_BGR2GRAY);
    std::set<int> levels(gray.begin<uchar>(), gray.end<uchar>());
    EXPECT_GT(levels.size(), 10u);
    // The label strip carries text.
    EXPECT_GT(ink_share(label_strip(img, t), 128), 0.01);
    const cv::Mat d = drawing(img, t).clone();
    drawings.insert(std::string(d.datastart, d.dataend));
    for (int j = 0; j < i; ++j)
      EXPECT_FALSE(same_pixels(label_strip(img, t), label_strip(img, layout.tiles[j])))
          << "labels of part_" << i << " and part_" << j << " are identical";
  }
  // applaro's six parts are six different shapes seen from one view.
  EXPECT_EQ(static_cast<int>(drawings.size()), item.parts_ct);
}

TEST(PartsOverview, SameInputsGiveTheSameBytesAndASecondCallIsCached) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir a, b;
  const Item& item = real_item(root, "Chair/applaro");
  const PartsOverview first = render_parts_overview(item, a.path());
  const PartsOverview other = render_parts_overview(item, b.path());
  EXPECT_EQ(sha256_file(first.image), sha256_file(other.image));
  EXPECT_EQ(first.image.filename(), other.image.filename());

  const auto mtime = fs::last_write_time(first.image);
  const PartsOverview again = render_parts_overview(item, a.path());
  EXPECT_TRUE(again.cached);
  EXPECT_EQ(again.image, first.image);
  EXPECT_EQ(fs::last_write_time(first.image), mtime);

  // Another flag, another file.
  OverviewOptions small;
  small.tile_px = 128;
  const PartsOverview resized = render_parts_overview(item, a.path(), small);
  EXPECT_FALSE(resized.cached);
  EXPECT_NE(resized.image, first.image);
  EXPECT_EQ(rar::read_image(resized.image).width, overview_layout(item.parts_ct, small).width);
}

TEST(PartsOverview, MissingAndCorruptMeshesBecomeLabelledPlaceholders) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work, inputs;
  // A mesh the dataset lacks, plus one we break: a garbage OBJ in place of part 1.
  Item item = real_item(root, "Chair/applaro");
  item.name = "applaro_broken";
  const fs::path corrupt = inputs.path() / "01.obj";
  write_file_atomic(corrupt, "v 0 0 nonsense\nf 1 2 999\n");
  item.assets.meshes[1] = corrupt;
  item.assets.meshes[4].clear();
  item.assets.missing_parts = {4};

  const PartsOverview ov = render_parts_overview(item, work.path());
  EXPECT_EQ(ov.placeholder_parts, (std::vector<int>{1, 4}));
  ASSERT_EQ(ov.warnings.size(), 2u);
  for (const auto& w : ov.warnings) EXPECT_NE(w.find("Chair/applaro_broken"), std::string::npos);
  EXPECT_NE(ov.warnings[0].find("part_1"), std::string::npos) << ov.warnings[0];
  EXPECT_NE(ov.warnings[0].find(corrupt.string()), std::string::npos) << ov.warnings[0];
  EXPECT_NE(ov.warnings[1].find("part_4"), std::string::npos) << ov.warnings[1];

  const cv::Mat img = rar::bgr_mat_of(rar::read_image(ov.image));
  ASSERT_FALSE(img.empty());
  const OverviewLayout layout = overview_layout(item.parts_ct);
  // The two placeholders look alike (same hatching and text) and unlike any drawn part.
  const cv::Mat p1 = drawing(img, layout.tiles[1]), p4 = drawing(img, layout.tiles[4]);
  EXPECT_TRUE(same_pixels(p1, p4));
  EXPECT_FALSE(same_pixels(p1, drawing(img, layout.tiles[0])));
  EXPECT_GT(ink_share(label_strip(img, layout.tiles[1]), 128),
            ink_share(label_strip(img, layout.tiles[0]), 128))
      << "the placeholder label 'part_1: mesh missing' is longer than 'part_0'";

  // The real item has a part the dataset lacks: same behaviour, and the cache keeps it.
  const Item& bernhard = real_item(root, "Chair/bernhard");
  ASSERT_FALSE(bernhard.assets.missing_parts.empty());
  const PartsOverview b1 = render_parts_overview(bernhard, work.path());
  const PartsOverview b2 = render_parts_overview(bernhard, work.path());
  EXPECT_EQ(b1.placeholder_parts, bernhard.assets.missing_parts);
  EXPECT_TRUE(b2.cached);
  EXPECT_EQ(b2.placeholder_parts, b1.placeholder_parts);
  EXPECT_EQ(b2.warnings.size(), b1.warnings.size());
}

}  // namespace
}  // namespace rar
