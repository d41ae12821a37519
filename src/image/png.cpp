// PNG through libpng. libpng reports errors by longjmp: the functions that call setjmp
// (decode_png_c, encode_png_c) are C-style, with only trivially destructible locals, and the
// callbacks libpng calls have none either, so a longjmp never skips a C++ destructor. The
// error text lands in a fixed buffer and the C++ caller turns it into an exception.
#include <png.h>
#include <zlib.h>  // Z_RLE

#include <bit>
#include <cstdio>
#include <cstring>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

#include "image/codecs.hpp"

namespace rar {
namespace {

// Shared by the read and write callbacks: where the bytes come from or go, and the error.
struct PngIo {
  const unsigned char* in = nullptr;  // decoding: the whole file
  std::size_t in_size = 0, in_pos = 0;
  std::string* out = nullptr;  // encoding: the file being written
  char error[256] = {};
};

extern "C" void png_error_to_buffer(png_structp png, png_const_charp message) {
  auto* io = static_cast<PngIo*>(png_get_error_ptr(png));
  std::snprintf(io->error, sizeof io->error, "%s", message);
  png_longjmp(png, 1);
}

// Warnings (a known-bad sRGB profile, a bad CRC on an ancillary chunk libpng then drops)
// leave the pixels intact, so they are not errors.
extern "C" void png_ignore_warning(png_structp, png_const_charp) {}

extern "C" void png_read_from_memory(png_structp png, png_bytep dest, png_size_t n) {
  auto* io = static_cast<PngIo*>(png_get_io_ptr(png));
  if (io->in_size - io->in_pos < n)
    png_error(png, "truncated (the file ends before the image does)");
  std::memcpy(dest, io->in + io->in_pos, n);
  io->in_pos += n;
}

extern "C" void png_write_to_string(png_structp png, png_bytep src, png_size_t n) {
  auto* io = static_cast<PngIo*>(png_get_io_ptr(png));
  bool appended = true;
  try {
    io->out->append(reinterpret_cast<const char*>(src), n);
  } catch (const std::bad_alloc&) {
    appended = false;  // png_error longjmps, which must not leave a catch block
  }
  if (!appended) png_error(png, "out of memory");
}
extern "C" void png_flush_nothing(png_structp) {}

// libpng's structs, destroyed by the C++ caller, whose frame no longjmp crosses.
struct PngReadHandles {
  png_structp png = nullptr;
  png_infop info = nullptr;
  ~PngReadHandles() { png_destroy_read_struct(&png, info ? &info : nullptr, nullptr); }
};
struct PngWriteHandles {
  png_structp png = nullptr;
  png_infop info = nullptr;
  ~PngWriteHandles() { png_destroy_write_struct(&png, info ? &info : nullptr); }
};

// Decodes into *out, using *rows for the row pointers. Returns false with io->error set.
// Allocations of *out and *rows may throw std::bad_alloc, which is safe: no libpng frame is
// active then.
bool decode_png_c(PngIo* io, PngReadHandles* h, Image* out, std::vector<png_bytep>* rows) {
  h->png =
      png_create_read_struct(PNG_LIBPNG_VER_STRING, io, png_error_to_buffer, png_ignore_warning);
  if (!h->png) {
    std::snprintf(io->error, sizeof io->error, "cannot create a libpng reader");
    return false;
  }
  h->info = png_create_info_struct(h->png);
  if (!h->info) {
    std::snprintf(io->error, sizeof io->error, "cannot create a libpng reader");
    return false;
  }
  if (setjmp(png_jmpbuf(h->png))) return false;
  png_set_read_fn(h->png, io, png_read_from_memory);
  png_read_info(h->png, h->info);
  const int colour = png_get_color_type(h->png, h->info);
  const int depth = png_get_bit_depth(h->png, h->info);
  if (colour == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(h->png);
  if (colour == PNG_COLOR_TYPE_GRAY && depth < 8) png_set_expand_gray_1_2_4_to_8(h->png);
  if (png_get_valid(h->png, h->info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(h->png);
  if (depth == 16 && std::endian::native == std::endian::little) png_set_swap(h->png);
  png_set_interlace_handling(h->png);
  png_read_update_info(h->png, h->info);

  const png_uint_32 width = png_get_image_width(h->png, h->info);
  const png_uint_32 height = png_get_image_height(h->png, h->info);
  const std::size_t row_bytes = png_get_rowbytes(h->png, h->info);
  if (width == 0 || height == 0 || row_bytes == 0) png_error(h->png, "the image has no pixels");
  if (row_bytes > image_detail::kMaxDecodedBytes / height)
    png_error(h->png, "unsupported: the image is larger than 1 GiB decoded");
  out->width = static_cast<int>(width);
  out->height = static_cast<int>(height);
  out->channels = png_get_channels(h->png, h->info);
  out->bit_depth = png_get_bit_depth(h->png, h->info);
  if (row_bytes != width * static_cast<std::size_t>(out->channels) * (out->bit_depth / 8))
    png_error(h->png, "unsupported sample layout");
  out->data.resize(row_bytes * height);
  rows->resize(height);
  for (png_uint_32 y = 0; y < height; ++y) (*rows)[y] = out->data.data() + y * row_bytes;
  png_read_image(h->png, rows->data());
  // Reading to IEND is what tells a complete file from one cut after its last IDAT chunk.
  png_read_end(h->png, nullptr);
  return true;
}

bool encode_png_c(PngIo* io, PngWriteHandles* h, const Image* image, int compression,
                  std::vector<png_bytep>* rows) {
  h->png =
      png_create_write_struct(PNG_LIBPNG_VER_STRING, io, png_error_to_buffer, png_ignore_warning);
  if (!h->png) {
    std::snprintf(io->error, sizeof io->error, "cannot create a libpng writer");
    return false;
  }
  h->info = png_create_info_struct(h->png);
  if (!h->info) {
    std::snprintf(io->error, sizeof io->error, "cannot create a libpng writer");
    return false;
  }
  if (setjmp(png_jmpbuf(h->png))) return false;
  png_set_write_fn(h->png, io, png_write_to_string, png_flush_nothing);
  static constexpr int kColourType[] = {PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_GRAY_ALPHA,
                                        PNG_COLOR_TYPE_RGB, PNG_COLOR_TYPE_RGB_ALPHA};
  png_set_IHDR(h->png, h->info, static_cast<png_uint_32>(image->width),
               static_cast<png_uint_32>(image->height), image->bit_depth,
               kColourType[image->channels - 1], PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_set_compression_level(h->png, compression);
  if (compression == 0) png_set_filter(h->png, PNG_FILTER_TYPE_BASE, PNG_FILTER_NONE);
  if (compression == 1) {  // OpenCV's fast default (image.hpp)
    png_set_filter(h->png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);
    png_set_compression_strategy(h->png, Z_RLE);
  }
  png_write_info(h->png, h->info);
  if (image->bit_depth == 16 && std::endian::native == std::endian::little) png_set_swap(h->png);
  png_write_image(h->png, rows->data());
  png_write_end(h->png, nullptr);
  return true;
}

}  // namespace

namespace image_detail {

bool looks_like_png(std::string_view bytes) {
  return bytes.size() >= 8 &&
         png_sig_cmp(reinterpret_cast<png_const_bytep>(bytes.data()), 0, 8) == 0;
}

Image decode_png(std::string_view bytes, std::string_view what) {
  PngIo io;
  io.in = reinterpret_cast<const unsigned char*>(bytes.data());
  io.in_size = bytes.size();
  PngReadHandles handles;
  Image image;
  std::vector<png_bytep> rows;
  if (!decode_png_c(&io, &handles, &image, &rows))
    throw std::runtime_error(std::string(what) + ": not a readable PNG: " + io.error);
  return image;
}

}  // namespace image_detail

std::string encode_png(const Image& image, int compression) {
  if (image.empty() || image.channels < 1 || image.channels > 4 ||
      (image.bit_depth != 8 && image.bit_depth != 16) ||
      image.data.size() != static_cast<std::size_t>(image.width) * image.height * image.channels *
                               (image.bit_depth / 8))
    throw std::invalid_argument(
        "encode_png: empty or inconsistent image (" + std::to_string(image.width) + "x" +
        std::to_string(image.height) + ", " + std::to_string(image.channels) + " channels, " +
        std::to_string(image.bit_depth) + "-bit, " + std::to_string(image.data.size()) + " bytes)");
  if (compression < 0 || compression > 9)
    throw std::invalid_argument("encode_png: compression must be 0-9, got " +
                                std::to_string(compression));
  const std::size_t row_bytes =
      static_cast<std::size_t>(image.width) * image.channels * (image.bit_depth / 8);
  std::vector<png_bytep> rows(image.height);
  for (int y = 0; y < image.height; ++y)
    rows[y] = const_cast<png_bytep>(image.data.data() + y * row_bytes);
  std::string out;
  out.reserve(image.data.size() / 2 + 1024);
  PngIo io;
  io.out = &out;
  PngWriteHandles handles;
  if (!encode_png_c(&io, &handles, &image, compression, &rows))
    throw std::runtime_error(std::string("encode_png: ") + io.error);
  return out;
}

}  // namespace rar
