// The image stage: PNG and JPEG round trips, the PNG layouts the decoder expands (checked
// against pixels computed by tests/image/fixtures/make_fixtures.py without libpng), JPEGs
// checked against djpeg's decode, CMYK JPEGs written here through libjpeg, truncated and
// non-image files, and the pixel operations against hand computations (and OpenCV's
// INTER_AREA where OpenCV is still built).
#include <gtest/gtest.h>

#include <cstdio>
// jpeglib.h needs size_t and FILE declared first.
#include <jpeglib.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "rar/image.hpp"
#include "rar/util.hpp"
#include "support.hpp"

#ifdef RAR_IMAGE_TEST_OPENCV
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#endif

namespace fs = std::filesystem;
using rar::Image;

namespace {

const fs::path kFixtures = fs::path(RAR_SOURCE_DIR) / "tests/image/fixtures";

Image make(int w, int h, int ch, int depth = 8) {
  Image im;
  im.width = w;
  im.height = h;
  im.channels = ch;
  im.bit_depth = depth;
  im.data.resize(static_cast<std::size_t>(w) * h * ch * (depth / 8));
  return im;
}

// A smooth pattern (JPEG-friendly: no edges) with every channel different; up to 64x64.
Image pattern(int w, int h, int ch) {
  Image im = make(w, h, ch);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < ch; ++c)
        im.data[(y * w + x) * ch + c] = static_cast<std::uint8_t>(x * 2 + y + c * 30);
  return im;
}

// The .expect files of make_fixtures.py: "W H C D\n" then samples, 16-bit big-endian.
Image read_expect(const fs::path& p) {
  const std::string bytes = rar::read_file(p);
  const auto nl = bytes.find('\n');
  std::istringstream header(bytes.substr(0, nl));
  int w, h, c, d;
  header >> w >> h >> c >> d;
  Image im = make(w, h, c, d);
  const std::string body = bytes.substr(nl + 1);
  EXPECT_EQ(body.size(), im.data.size()) << p;
  if (d == 8) {
    std::memcpy(im.data.data(), body.data(), std::min(body.size(), im.data.size()));
  } else {
    for (std::size_t i = 0; 2 * i + 1 < body.size() && 2 * i + 1 < im.data.size(); ++i) {
      const std::uint16_t v =
          static_cast<std::uint16_t>((static_cast<unsigned char>(body[2 * i]) << 8) |
                                     static_cast<unsigned char>(body[2 * i + 1]));
      std::memcpy(im.data.data() + 2 * i, &v, 2);
    }
  }
  return im;
}

// djpeg's binary PGM/PPM (maxval 255).
Image read_pnm(const fs::path& p) {
  const std::string bytes = rar::read_file(p);
  std::istringstream in(bytes);
  std::string magic;
  int w, h, maxval;
  in >> magic >> w >> h >> maxval;
  in.get();  // the single whitespace before the samples
  Image im = make(w, h, magic == "P5" ? 1 : 3);
  in.read(reinterpret_cast<char*>(im.data.data()), static_cast<std::streamsize>(im.data.size()));
  EXPECT_EQ(maxval, 255);
  EXPECT_TRUE(in) << p << " is shorter than its header says";
  return im;
}

int max_abs_diff(const Image& a, const Image& b) {
  EXPECT_EQ(a.data.size(), b.data.size());
  int worst = 0;
  for (std::size_t i = 0; i < std::min(a.data.size(), b.data.size()); ++i)
    worst = std::max(worst, std::abs(int(a.data[i]) - int(b.data[i])));
  return worst;
}

void expect_same_shape(const Image& got, const Image& want) {
  EXPECT_EQ(got.width, want.width);
  EXPECT_EQ(got.height, want.height);
  EXPECT_EQ(got.channels, want.channels);
  EXPECT_EQ(got.bit_depth, want.bit_depth);
}

// Runs f and returns its std::runtime_error's message ("" if it did not throw one).
template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

// A CMYK JPEG through libjpeg: `adobe` writes the Adobe marker and stores 255 - ink, as
// Photoshop does; otherwise plain ink values and no Adobe marker.
std::string cmyk_jpeg(const std::vector<std::uint8_t>& ink, int w, int h, bool adobe) {
  jpeg_compress_struct cinfo;
  jpeg_error_mgr err;
  cinfo.err = jpeg_std_error(&err);
  jpeg_create_compress(&cinfo);
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&cinfo, &buf, &size);
  cinfo.image_width = w;
  cinfo.image_height = h;
  cinfo.input_components = 4;
  cinfo.in_color_space = JCS_CMYK;
  jpeg_set_defaults(&cinfo);
  jpeg_set_colorspace(&cinfo, JCS_CMYK);
  cinfo.write_Adobe_marker = adobe ? TRUE : FALSE;
  jpeg_set_quality(&cinfo, 95, TRUE);
  jpeg_start_compress(&cinfo, TRUE);
  std::vector<std::uint8_t> row(static_cast<std::size_t>(w) * 4);
  while (cinfo.next_scanline < cinfo.image_height) {
    for (std::size_t i = 0; i < row.size(); ++i) {
      const std::uint8_t v = ink[cinfo.next_scanline * row.size() + i];
      row[i] = adobe ? 255 - v : v;
    }
    JSAMPROW r = row.data();
    jpeg_write_scanlines(&cinfo, &r, 1);
  }
  jpeg_finish_compress(&cinfo);
  std::string out(reinterpret_cast<char*>(buf), size);
  jpeg_destroy_compress(&cinfo);
  std::free(buf);
  return out;
}

class ImageFiles : public ::testing::Test {
 protected:
  rar::test::TempDir tmp;
  fs::path file(const std::string& name) { return tmp.path() / name; }
};

}  // namespace

TEST_F(ImageFiles, PngRoundTripIsExactForEveryLayout) {
  for (int ch = 1; ch <= 4; ++ch)
    for (int depth : {8, 16}) {
      Image im = make(13, 7, ch, depth);
      for (std::size_t i = 0; i < im.data.size(); ++i)
        im.data[i] = static_cast<std::uint8_t>(i * 37 + 11);
      // 0 stores, 1 is the fast (OpenCV-like) tuning, 6 and 9 let libpng pick filters.
      for (int level : {0, 1, 6, 9}) {
        const fs::path p = file("rt" + std::to_string(ch) + "_" + std::to_string(depth) + "_" +
                                std::to_string(level) + ".png");
        rar::write_png(p, im, level);
        const Image back = rar::read_image(p);
        expect_same_shape(back, im);
        EXPECT_EQ(back.data, im.data) << ch << " channels, " << depth << "-bit, level " << level;
      }
    }
}

TEST_F(ImageFiles, SixteenBitSamplesAreNativeEndianAndBigEndianInTheFile) {
  Image im = make(1, 1, 1, 16);
  const std::uint16_t v = 0x1234;
  std::memcpy(im.data.data(), &v, 2);
  const std::string png = rar::encode_png(im);
  // IDAT holds the filter byte then 0x12 0x34; the stored bytes must decode back to 0x1234.
  const Image back = rar::decode_image(png, "one pixel");
  std::uint16_t got;
  std::memcpy(&got, back.data.data(), 2);
  EXPECT_EQ(got, 0x1234);
  EXPECT_EQ(rar::to_rgb8(back).data[0], (0x1234 + 128) / 257);
}

TEST_F(ImageFiles, JpegRoundTripIsCloseForGreyAndRgb) {
  for (int ch : {1, 3}) {
    const Image im = pattern(64, 48, ch);
    const fs::path p = file("rt" + std::to_string(ch) + ".jpg");
    rar::write_jpeg(p, im, 95);
    const Image back = rar::read_image(p);
    expect_same_shape(back, im);
    double sum = 0;
    for (std::size_t i = 0; i < im.data.size(); ++i)
      sum += std::abs(int(im.data[i]) - int(back.data[i]));
    EXPECT_LT(sum / im.data.size(), 3.0) << ch << " channels";
  }
}

TEST_F(ImageFiles, JpegOfRgbaIsCompositedOnWhite) {
  Image im = make(16, 16, 4);
  for (std::size_t p = 0; p < 256; ++p) {
    im.data[p * 4 + 0] = 0;
    im.data[p * 4 + 1] = 0;
    im.data[p * 4 + 2] = 0;
    im.data[p * 4 + 3] = 0;  // fully transparent black: white paper
  }
  const Image back = rar::decode_image(rar::encode_jpeg(im), "rgba jpeg");
  EXPECT_EQ(back.channels, 3);
  for (std::uint8_t v : back.data) EXPECT_GE(v, 250);
}

TEST(ImageFixtures, PngLayoutsDecodeToTheIndependentlyComputedPixels) {
  for (const char* name : {"palette_trns.png", "palette2.png", "grey4.png", "grey1.png",
                           "rgb16.png", "rgb_trns.png", "interlaced.png"}) {
    SCOPED_TRACE(name);
    const Image got = rar::read_image(kFixtures / name);
    const Image want = read_expect(kFixtures / (std::string(name) + ".expect"));
    expect_same_shape(got, want);
    EXPECT_EQ(got.data, want.data);
  }
}

TEST(ImageFixtures, JpegsDecodeLikeDjpeg) {
  for (auto [jpg, ref] :
       {std::pair{"progressive.jpg", "progressive.ppm"}, std::pair{"grey.jpg", "grey.pgm"}}) {
    SCOPED_TRACE(jpg);
    const Image got = rar::read_image(kFixtures / jpg);
    const Image want = read_pnm(kFixtures / ref);
    expect_same_shape(got, want);
    EXPECT_LE(max_abs_diff(got, want), 1);
  }
  // The fixture really is progressive (SOF2), so the test means what it says.
  EXPECT_NE(rar::read_file(kFixtures / "progressive.jpg").find("\xFF\xC2"), std::string::npos);
}

TEST(ImageJpeg, CmykAdobeInvertedAndPlainBecomeRgb) {
  // Four flat 16x16 blocks side by side: cyan ink, magenta+yellow (red), 50% black, none.
  const int w = 64, h = 16;
  const std::uint8_t inks[4][4] = {{255, 0, 0, 0}, {0, 255, 255, 0}, {0, 0, 0, 128}, {0, 0, 0, 0}};
  const std::uint8_t rgb[4][3] = {{0, 255, 255}, {255, 0, 0}, {127, 127, 127}, {255, 255, 255}};
  std::vector<std::uint8_t> ink(static_cast<std::size_t>(w) * h * 4);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 4; ++c) ink[(y * w + x) * 4 + c] = inks[x / 16][c];
  for (bool adobe : {true, false}) {
    SCOPED_TRACE(adobe ? "Adobe (inverted)" : "plain");
    const Image im = rar::decode_image(cmyk_jpeg(ink, w, h, adobe), "cmyk");
    ASSERT_EQ(im.channels, 3);
    for (int block = 0; block < 4; ++block)
      for (int c = 0; c < 3; ++c) {
        // The middle of each block, away from the edges' ringing.
        const int v = im.data[(8 * w + block * 16 + 8) * 3 + c];
        EXPECT_NEAR(v, rgb[block][c], 4) << "block " << block << " channel " << c;
      }
  }
}

TEST_F(ImageFiles, TruncatedPngIsAnErrorNamingTheFile) {
  const std::string png = rar::encode_png(pattern(40, 30, 3));
  for (std::size_t keep : {png.size() / 2, png.size() - 12 /* no IEND */, std::size_t{20}}) {
    const fs::path p = file("cut" + std::to_string(keep) + ".png");
    rar::write_file_atomic(p, std::string_view(png).substr(0, keep));
    const std::string e = error_of([&] { rar::read_image(p); });
    EXPECT_NE(e.find(p.string()), std::string::npos) << e;
    EXPECT_NE(e.find("PNG"), std::string::npos) << e;
  }
  const fs::path half = file("cut" + std::to_string(png.size() / 2) + ".png");
  EXPECT_NE(error_of([&] { rar::read_image(half); }).find("truncated"), std::string::npos);
}

TEST_F(ImageFiles, TruncatedJpegIsAnErrorNotAHalfImage) {
  for (bool progressive : {false, true}) {
    const std::string jpg = progressive ? rar::read_file(kFixtures / "progressive.jpg")
                                        : rar::encode_jpeg(pattern(64, 64, 3));
    const fs::path p = file(progressive ? "cut_progressive.jpg" : "cut.jpg");
    rar::write_file_atomic(p, std::string_view(jpg).substr(0, jpg.size() * 2 / 3));
    const std::string e = error_of([&] { rar::read_image(p); });
    EXPECT_NE(e.find(p.string()), std::string::npos) << e;
    EXPECT_NE(e.find("truncated"), std::string::npos) << e;
  }
}

// Every prefix of a file, and the file with any one byte flipped, is either an image of the
// right size or a std::runtime_error: never a crash, a hang or a longjmp gone astray (the
// sanitizer build of tools/test.sh runs this too).
TEST(ImageCodecs, EveryPrefixAndEveryFlippedByteIsAnImageOrACleanError) {
  const std::string png = rar::encode_png(pattern(12, 9, 4));
  const std::string jpg = rar::encode_jpeg(pattern(20, 18, 3), 80);
  const std::string progressive = rar::read_file(kFixtures / "progressive.jpg");
  for (const std::string* file : {&png, &jpg, &progressive}) {
    for (std::size_t keep = 0; keep < file->size(); ++keep)
      EXPECT_NE(
          error_of([&] { rar::decode_image(std::string_view(*file).substr(0, keep), "cut"); }), "")
          << "a prefix of " << keep << " of " << file->size() << " bytes decoded";
    for (std::size_t at = 0; at < file->size(); ++at) {
      std::string bad = *file;
      bad[at] = static_cast<char>(bad[at] ^ 0x5A);
      try {
        const Image im = rar::decode_image(bad, "flipped");
        EXPECT_EQ(im.data.size(), static_cast<std::size_t>(im.width) * im.height * im.channels *
                                      (im.bit_depth / 8));
      } catch (const std::runtime_error&) {
      }
    }
  }
}

TEST_F(ImageFiles, NonImagesAreErrorsThatSayWhatTheFileIs) {
  const fs::path text = file("notes.png"), bmp = file("scan.bmp"), empty = file("empty.jpg");
  rar::write_file_atomic(text, "just some text, not pixels\n");
  rar::write_file_atomic(bmp, std::string("BM") + std::string(60, '\0'));
  rar::write_file_atomic(empty, "");
  std::string e = error_of([&] { rar::read_image(text); });
  EXPECT_NE(e.find(text.string()), std::string::npos) << e;
  EXPECT_NE(e.find("not an image"), std::string::npos) << e;
  e = error_of([&] { rar::read_image(bmp); });
  EXPECT_NE(e.find("unsupported image format: a BMP image"), std::string::npos) << e;
  e = error_of([&] { rar::read_image(empty); });
  EXPECT_NE(e.find("empty"), std::string::npos) << e;
  e = error_of([&] { rar::read_image(file("missing.png")); });
  EXPECT_NE(e.find("missing.png"), std::string::npos) << e;
  EXPECT_THROW(rar::encode_png(Image{}), std::invalid_argument);
}

TEST(ImagePixels, ToRgb8CompositesAlphaOnWhiteAndExpandsGrey) {
  Image ga = make(2, 1, 2);
  ga.data = {100, 255, 100, 0};  // opaque grey 100; transparent
  EXPECT_EQ(rar::to_rgb8(ga).data, (std::vector<std::uint8_t>{100, 100, 100, 255, 255, 255}));
  Image rgba = make(1, 1, 4);
  rgba.data = {0, 100, 200, 128};
  // (v * a + 255 * (255 - a)) / 255, truncated: the formula vlm/images.cpp has always used.
  EXPECT_EQ(rar::to_rgb8(rgba).data,
            (std::vector<std::uint8_t>{(0 * 128 + 255 * 127) / 255, (100 * 128 + 255 * 127) / 255,
                                       (200 * 128 + 255 * 127) / 255}));
}

TEST(ImagePixels, ToGrey8UsesOpenCvsFixedPointLuma) {
  Image rgb = make(4, 1, 3);
  rgb.data = {255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 200, 77};
  const Image g = rar::to_grey8(rgb);
  ASSERT_EQ(g.channels, 1);
  auto luma = [](int r, int gr, int b) { return (r * 4899 + gr * 9617 + b * 1868 + 8192) >> 14; };
  EXPECT_EQ(g.data, (std::vector<std::uint8_t>{
                        std::uint8_t(luma(255, 0, 0)), std::uint8_t(luma(0, 255, 0)),
                        std::uint8_t(luma(0, 0, 255)), std::uint8_t(luma(10, 200, 77))}));
  EXPECT_EQ(g.data[0], 76);  // round(0.299 * 255)
}

TEST(ImagePixels, ResizeAreaAveragesExactlyByCoveredArea) {
  // 4x4 -> 2x2: each output is the mean of a 2x2 block.
  Image a = make(4, 4, 1);
  for (int i = 0; i < 16; ++i) a.data[i] = static_cast<std::uint8_t>(i * 10);
  EXPECT_EQ(rar::resize_area(a, 2, 2).data,
            (std::vector<std::uint8_t>{(0 + 10 + 40 + 50) / 4, (20 + 30 + 60 + 70) / 4,
                                       (80 + 90 + 120 + 130) / 4, (100 + 110 + 140 + 150) / 4}));
  // 3 -> 2 (scale 1.5): [0, 1.5) = 1 * s0 + 0.5 * s1, [1.5, 3) = 0.5 * s1 + 1 * s2, over 1.5.
  Image b = make(3, 1, 2);
  b.data = {0, 255, 30, 255, 90, 0};
  EXPECT_EQ(rar::resize_area(b, 2, 1).data, (std::vector<std::uint8_t>{10, 255, 70, 85}));
  // Upscaling is bilinear with half-pixel centres: [0, 100] -> [0, 25, 75, 100].
  Image c = make(2, 1, 1);
  c.data = {0, 100};
  EXPECT_EQ(rar::resize_area(c, 4, 1).data, (std::vector<std::uint8_t>{0, 25, 75, 100}));
  EXPECT_THROW(rar::resize_area(make(2, 2, 1, 16), 1, 1), std::invalid_argument);
  EXPECT_THROW(rar::resize_area(a, 0, 1), std::invalid_argument);
}

// Whole factors (the integer path) and fractional ones (the weighted path) both give the
// exact box mean of the covered area, rounded, within +-1.
TEST(ImagePixels, ResizeAreaIsTheBoxMeanWithinOneForWholeAndFractionalFactors) {
  Image src = make(240, 180, 3);
  std::uint32_t seed = 7;
  for (auto& v : src.data)
    v = static_cast<std::uint8_t>((seed = seed * 1664525 + 1013904223) >> 24);
  for (auto [w, h] : {std::pair{60, 45}, std::pair{80, 60}, std::pair{24, 18}, std::pair{240, 60},
                      std::pair{77, 51}, std::pair{1, 1}}) {
    const Image ours = rar::resize_area(src, w, h);
    ASSERT_EQ(ours.width, w);
    ASSERT_EQ(ours.height, h);
    const double sx = 240.0 / w, sy = 180.0 / h;
    int worst = 0;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c) {
          double sum = 0;
          for (int j = static_cast<int>(y * sy); j < 180 && j < (y + 1) * sy; ++j)
            for (int i = static_cast<int>(x * sx); i < 240 && i < (x + 1) * sx; ++i) {
              const double ox = std::min((x + 1) * sx, i + 1.0) - std::max(x * sx, 1.0 * i);
              const double oy = std::min((y + 1) * sy, j + 1.0) - std::max(y * sy, 1.0 * j);
              sum += ox * oy * src.data[(static_cast<std::size_t>(j) * 240 + i) * 3 + c];
            }
          const int want = static_cast<int>(std::lround(sum / (sx * sy)));
          worst = std::max(
              worst, std::abs(want - ours.data[(static_cast<std::size_t>(y) * w + x) * 3 + c]));
        }
    EXPECT_LE(worst, 1) << w << "x" << h;
  }
}

#ifdef RAR_IMAGE_TEST_OPENCV
TEST(ImagePixels, ResizeAreaMatchesOpenCvInterAreaWithinOne) {
  const Image src = [] {
    Image im = make(517, 311, 3);
    std::uint32_t s = 12345;
    for (auto& v : im.data) v = static_cast<std::uint8_t>((s = s * 1664525 + 1013904223) >> 24);
    return im;
  }();
  for (auto [w, h] :
       {std::pair{100, 60}, std::pair{258, 155}, std::pair{7, 300}, std::pair{33, 33}}) {
    const Image ours = rar::resize_area(src, w, h);
    const cv::Mat in(src.height, src.width, CV_8UC3, const_cast<std::uint8_t*>(src.data.data()));
    cv::Mat ref;
    cv::resize(in, ref, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    Image theirs = make(w, h, 3);
    std::memcpy(theirs.data.data(), ref.data, theirs.data.size());
    EXPECT_LE(max_abs_diff(ours, theirs), 1) << w << "x" << h;
  }
}
#endif
