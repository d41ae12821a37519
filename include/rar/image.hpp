// Image files without OpenCV: PNG through libpng, JPEG through libjpeg-turbo, and the few
// pixel operations the stages need (to RGB, to grey, area resize). OpenCV's imgcodecs used to
// do this and pulled ~150 shared libraries (GDAL, HDF5, x265, ...) into every start of the
// binary; these two codec libraries are small and already on every system.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace rar {

// Pixels row by row from the top, channels interleaved: 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA
// (RGB order, not OpenCV's BGR).
struct Image {
  int width = 0, height = 0, channels = 0;
  int bit_depth = 8;               // 8 or 16 (16-bit samples are native-endian uint16)
  std::vector<std::uint8_t> data;  // width*height*channels*(bit_depth/8) bytes
  bool empty() const { return width == 0 || height == 0 || data.empty(); }
};

// Reads a PNG or a JPEG, told apart by its signature (not by the file name). PNG: palette
// becomes RGB or RGBA, tRNS becomes alpha, 1/2/4-bit grey is expanded to 8 bits, 16-bit
// stays 16-bit, interlaced images are de-interlaced. JPEG: grey stays grey; YCbCr, RGB and
// CMYK (Adobe's inverted CMYK too) become RGB. Throws std::runtime_error naming the file and
// what is wrong (cannot be read, truncated, not a PNG or JPEG, unsupported); a truncated file
// is an error, never a partly grey image.
Image read_image(const std::filesystem::path& path);

// As read_image, from bytes in memory; `what` names the source in errors (a path, "page 3
// of x.pdf", ...).
Image decode_image(std::string_view bytes, std::string_view what);

// PNG of any Image (1-4 channels, 8 or 16 bits); compression is zlib's level 0-9. Level 1 is
// tuned for speed as OpenCV's imencode default was (every row SUB-filtered, zlib's run-length
// strategy: about as fast as storing, and much smaller for rendered pages); level 0 stores
// unfiltered rows; 2-9 let libpng choose each row's filter.
// Throws std::invalid_argument for an empty or inconsistent Image.
std::string encode_png(const Image& image, int compression = 6);

// Baseline JPEG; quality 1-100. 1- and 3-channel 8-bit images are written as they are
// (grey / YCbCr); any other Image is converted with to_rgb8 first.
std::string encode_jpeg(const Image& image, int quality = 90);

// encode_png / encode_jpeg written with rar::write_file_atomic (a reader never sees half a
// file). Errors name the file.
void write_png(const std::filesystem::path& path, const Image& image, int compression = 6);
void write_jpeg(const std::filesystem::path& path, const Image& image, int quality = 90);

// 8-bit RGB: alpha is composited on white (a transparent page is white paper), grey is
// expanded to three channels, 16-bit samples are scaled by 1/257 (rounded).
Image to_rgb8(const Image& image);

// 8-bit luma with the weights OpenCV's COLOR_RGB2GRAY uses (0.299 R + 0.587 G + 0.114 B, in
// its fixed-point form); colour is first made RGB with to_rgb8 (alpha on white).
Image to_grey8(const Image& image);

// Resizes an 8-bit image (any channel count) to width x height. Downscaling averages every
// source pixel by the fraction of it that each destination pixel covers (an exact box
// filter, OpenCV's INTER_AREA: equal to it within +-1 per sample); upscaling is bilinear
// with half-pixel centres. Throws std::invalid_argument for a 16-bit image or a size < 1.
Image resize_area(const Image& image, int width, int height);

// The work dir's thumbnail cache, which `rar-eval view` shows and `prepare`/`run` fill as
// they write pages and overviews (so a view after them makes none): JPEGs of at most `px`
// on the longest side, content-addressed by the SHA-256 of the source file's bytes and the
// settings, <work>/view-thumbs/<sha256>-<px>q<quality>.jpg. A changed source gets a new
// name, so a cached file is never stale.
inline constexpr int kThumbnailPx = 320;
inline constexpr int kThumbnailQuality = 80;
std::filesystem::path thumbnail_cache_dir(const std::filesystem::path& work_dir);
std::string thumbnail_key(const std::string& source_sha256, int px = kThumbnailPx,
                          int quality = kThumbnailQuality);
std::filesystem::path thumbnail_path(const std::filesystem::path& work_dir,
                                     const std::string& source_sha256, int px = kThumbnailPx,
                                     int quality = kThumbnailQuality);
// `image` as RGB, shrunk by resize_area so that its longest side is at most `px`.
Image thumbnail_of(const Image& image, int px = kThumbnailPx);
// Writes the thumbnail of an image file's pixels into the cache at `file` unless it is
// there already; returns whether it wrote one. Errors name the file.
bool write_thumbnail(const std::filesystem::path& file, const Image& source, int px = kThumbnailPx,
                     int quality = kThumbnailQuality);
// The same from the source file's encoded bytes (PNG or JPEG), as the stages that write
// pages and overviews hold them: hashes them, and decodes them only when the thumbnail is
// not cached. `what` names the source in errors.
bool cache_thumbnail(const std::filesystem::path& work_dir, std::string_view encoded,
                     std::string_view what, int px = kThumbnailPx, int quality = kThumbnailQuality);

}  // namespace rar
