// read_image / decode_image (dispatch by signature), the file writers and the pixel
// operations: to_rgb8, to_grey8, resize_area.
#include "rar/image.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "image/codecs.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

// Names the formats people most often hand over by mistake, for the error message.
std::string what_format(std::string_view b) {
  auto starts = [&](std::string_view sig) { return b.substr(0, sig.size()) == sig; };
  if (starts("GIF87a") || starts("GIF89a")) return "a GIF image";
  if (starts("BM")) return "a BMP image";
  if (starts("RIFF") && b.size() >= 12 && b.substr(8, 4) == "WEBP") return "a WebP image";
  if (starts(std::string_view("II*\0", 4)) || starts(std::string_view("MM\0*", 4)))
    return "a TIFF image";
  if (starts("%PDF")) return "a PDF document";
  return "";
}

void check_consistent(const Image& image, const char* who) {
  if (image.empty() || image.channels < 1 || image.channels > 4 ||
      (image.bit_depth != 8 && image.bit_depth != 16) ||
      image.data.size() != static_cast<std::size_t>(image.width) * image.height * image.channels *
                               (image.bit_depth / 8))
    throw std::invalid_argument(
        std::string(who) + ": empty or inconsistent image (" + std::to_string(image.width) + "x" +
        std::to_string(image.height) + ", " + std::to_string(image.channels) + " channels, " +
        std::to_string(image.bit_depth) + "-bit, " + std::to_string(image.data.size()) + " bytes)");
}

// One destination sample as a weighted sum of source samples along one axis.
struct Tap {
  int index;
  float weight;
};
using Taps = std::vector<std::vector<Tap>>;  // per destination index

// Along an axis of n source samples to m destination samples: exact area (box) weights when
// shrinking, bilinear with half-pixel centres when growing, the identity when equal.
Taps axis_taps(int n, int m) {
  Taps taps(m);
  if (n == m) {
    for (int d = 0; d < m; ++d) taps[d] = {{d, 1.0f}};
  } else if (m < n) {
    const double scale = static_cast<double>(n) / m;
    for (int d = 0; d < m; ++d) {
      const double start = d * scale, end = std::min<double>(n, (d + 1) * scale);
      const double width = end - start;
      for (int s = static_cast<int>(std::floor(start)); s < n && s < end; ++s) {
        const double overlap = std::min<double>(end, s + 1) - std::max<double>(start, s);
        if (overlap > 1e-9) taps[d].push_back({s, static_cast<float>(overlap / width)});
      }
    }
  } else {
    const double scale = static_cast<double>(n) / m;
    for (int d = 0; d < m; ++d) {
      const double x = std::clamp((d + 0.5) * scale - 0.5, 0.0, static_cast<double>(n - 1));
      const int i = static_cast<int>(x);
      const double frac = x - i;
      if (i + 1 < n && frac > 0)
        taps[d] = {{i, static_cast<float>(1 - frac)}, {i + 1, static_cast<float>(frac)}};
      else
        taps[d] = {{i, 1.0f}};
    }
  }
  return taps;
}

// An 8-bit sample of a pixel of any depth (16-bit scaled by 1/257, rounded).
inline int sample8(const Image& image, std::size_t i) {
  if (image.bit_depth == 8) return image.data[i];
  std::uint16_t v;
  std::memcpy(&v, image.data.data() + 2 * i, 2);
  return (v + 128) / 257;
}

}  // namespace

Image decode_image(std::string_view bytes, std::string_view what) {
  if (bytes.empty()) throw std::runtime_error(std::string(what) + ": empty file, not an image");
  if (image_detail::looks_like_png(bytes)) return image_detail::decode_png(bytes, what);
  if (image_detail::looks_like_jpeg(bytes)) return image_detail::decode_jpeg(bytes, what);
  const std::string format = what_format(bytes);
  if (!format.empty())
    throw std::runtime_error(std::string(what) + ": unsupported image format: " + format +
                             " (only PNG and JPEG are read)");
  throw std::runtime_error(std::string(what) + ": not an image (neither a PNG nor a JPEG)");
}

Image read_image(const std::filesystem::path& path) {
  return decode_image(read_file(path), path.string());
}

void write_png(const std::filesystem::path& path, const Image& image, int compression) {
  try {
    write_file_atomic(path, encode_png(image, compression));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path.string() + ": " + e.what());
  }
}

void write_jpeg(const std::filesystem::path& path, const Image& image, int quality) {
  try {
    write_file_atomic(path, encode_jpeg(image, quality));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path.string() + ": " + e.what());
  }
}

Image to_rgb8(const Image& image) {
  check_consistent(image, "to_rgb8");
  if (image.channels == 3 && image.bit_depth == 8) return image;
  Image rgb;
  rgb.width = image.width;
  rgb.height = image.height;
  rgb.channels = 3;
  const std::size_t pixels = static_cast<std::size_t>(image.width) * image.height;
  rgb.data.resize(pixels * 3);
  const int ch = image.channels;
  const bool alpha = ch == 2 || ch == 4;
  const int colour = alpha ? ch - 1 : ch;  // 1 (grey) or 3
  for (std::size_t p = 0; p < pixels; ++p) {
    const std::size_t in = p * ch;
    const int a = alpha ? sample8(image, in + ch - 1) : 255;
    for (int c = 0; c < 3; ++c) {
      const int v = sample8(image, in + (colour == 1 ? 0 : c));
      // A transparent background becomes white, as a viewer shows it on white paper.
      rgb.data[p * 3 + c] = static_cast<std::uint8_t>(alpha ? (v * a + 255 * (255 - a)) / 255 : v);
    }
  }
  return rgb;
}

Image to_grey8(const Image& image) {
  check_consistent(image, "to_grey8");
  if (image.channels == 1 && image.bit_depth == 8) return image;
  const Image rgb = to_rgb8(image);
  Image grey;
  grey.width = rgb.width;
  grey.height = rgb.height;
  grey.channels = 1;
  const std::size_t pixels = static_cast<std::size_t>(rgb.width) * rgb.height;
  grey.data.resize(pixels);
  // OpenCV's COLOR_RGB2GRAY in its 14-bit fixed point: 0.299, 0.587, 0.114.
  constexpr int kR = 4899, kG = 9617, kB = 1868, kShift = 14;
  for (std::size_t p = 0; p < pixels; ++p) {
    const std::uint8_t* s = rgb.data.data() + p * 3;
    grey.data[p] = static_cast<std::uint8_t>(
        (s[0] * kR + s[1] * kG + s[2] * kB + (1 << (kShift - 1))) >> kShift);
  }
  return grey;
}

namespace {

// resize_area when both axes shrink by a whole factor (or keep their size): every
// destination sample is the mean of an fx x fy block, summed exactly in integers and
// rounded once; the same value the weighted float path gives, within +-1 (its float
// weights round), in a fraction of the time (no weights, loops the compiler vectorizes).
Image resize_by_whole_factor(const Image& image, int width, int height) {
  const int ch = image.channels, fx = image.width / width, fy = image.height / height;
  const std::size_t src_row = static_cast<std::size_t>(image.width) * ch;
  const std::uint32_t area = static_cast<std::uint32_t>(fx) * fy;
  Image out;
  out.width = width;
  out.height = height;
  out.channels = ch;
  out.data.resize(static_cast<std::size_t>(width) * height * ch);
  std::vector<std::uint32_t> line(src_row);
  for (int y = 0; y < height; ++y) {
    std::fill(line.begin(), line.end(), 0u);
    for (int r = 0; r < fy; ++r) {
      const std::uint8_t* s = image.data.data() + (static_cast<std::size_t>(y) * fy + r) * src_row;
      std::uint32_t* l = line.data();
      for (std::size_t i = 0; i < src_row; ++i) l[i] += s[i];
    }
    std::uint8_t* d = out.data.data() + static_cast<std::size_t>(y) * width * ch;
    for (int x = 0; x < width; ++x)
      for (int c = 0; c < ch; ++c) {
        std::uint32_t sum = 0;
        const std::uint32_t* l = line.data() + static_cast<std::size_t>(x) * fx * ch + c;
        for (int k = 0; k < fx; ++k) sum += l[static_cast<std::size_t>(k) * ch];
        d[x * ch + c] = static_cast<std::uint8_t>((sum + area / 2) / area);
      }
  }
  return out;
}

}  // namespace

Image resize_area(const Image& image, int width, int height) {
  check_consistent(image, "resize_area");
  if (image.bit_depth != 8)
    throw std::invalid_argument("resize_area: 8-bit images only (convert with to_rgb8 first)");
  if (width < 1 || height < 1)
    throw std::invalid_argument("resize_area: target size must be at least 1x1, got " +
                                std::to_string(width) + "x" + std::to_string(height));
  if (width == image.width && height == image.height) return image;
  if (width <= image.width && height <= image.height && image.width % width == 0 &&
      image.height % height == 0)
    return resize_by_whole_factor(image, width, height);
  const int ch = image.channels;
  const Taps columns = axis_taps(image.width, width), rows = axis_taps(image.height, height);
  Image out;
  out.width = width;
  out.height = height;
  out.channels = ch;
  out.data.resize(static_cast<std::size_t>(width) * height * ch);
  // Each destination row: the weighted sum of its source rows, then of its columns.
  const std::size_t src_row = static_cast<std::size_t>(image.width) * ch;
  std::vector<float> line(src_row);
  for (int y = 0; y < height; ++y) {
    std::fill(line.begin(), line.end(), 0.0f);
    for (const Tap& r : rows[y]) {
      const std::uint8_t* s = image.data.data() + r.index * src_row;
      for (std::size_t i = 0; i < src_row; ++i) line[i] += r.weight * s[i];
    }
    std::uint8_t* d = out.data.data() + static_cast<std::size_t>(y) * width * ch;
    for (int x = 0; x < width; ++x)
      for (int c = 0; c < ch; ++c) {
        float sum = 0;
        for (const Tap& t : columns[x]) sum += t.weight * line[t.index * ch + c];
        d[x * ch + c] = static_cast<std::uint8_t>(std::clamp(std::lround(sum), 0L, 255L));
      }
  }
  return out;
}

}  // namespace rar
