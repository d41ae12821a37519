// JPEG through libjpeg(-turbo). libjpeg's default error handler exits the process; ours
// (error_exit_to_jump) formats the message into a fixed buffer and longjmps back into the
// C-style function that called setjmp (decode_jpeg_c, encode_jpeg_c), whose locals are all
// trivially destructible, so no C++ destructor is skipped. The C++ caller then throws.
//
// A truncated file is an error, not a picture whose bottom is grey: libjpeg reports the end
// of data as a warning and pads with a fake EOI; emit_message_strict makes those warnings
// (premature end of file, premature end of a data segment) errors.
#include <cstdio>
// jpeglib.h needs size_t and FILE declared first.
#include <jerror.h>
#include <jpeglib.h>

#include <csetjmp>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

#include "image/codecs.hpp"

namespace rar {
namespace {

struct JpegErrors {
  jpeg_error_mgr manager;  // first, so that a j_common_ptr's err is a JpegErrors*
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {};
};

extern "C" void error_exit_to_jump(j_common_ptr cinfo) {
  auto* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, errors->message);
  std::longjmp(errors->jump, 1);
}

extern "C" void emit_message_strict(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  const int code = cinfo->err->msg_code;
  if (code == JWRN_JPEG_EOF || code == JWRN_HIT_MARKER) {
    auto* errors = reinterpret_cast<JpegErrors*>(cinfo->err);
    std::snprintf(errors->message, sizeof errors->message,
                  "truncated (the data ends before the image does)");
    std::longjmp(errors->jump, 1);
  }
  // Other warnings (extraneous bytes before a marker, ...) leave the pixels intact.
  cinfo->err->num_warnings++;
}

// Everything decode_jpeg_c touches, owned by the C++ caller.
struct JpegDecode {
  jpeg_decompress_struct cinfo;
  JpegErrors errors;
  bool created = false;
  const unsigned char* bytes = nullptr;
  unsigned long size = 0;
  Image* out = nullptr;
  bool cmyk = false;      // out holds 4-channel CMYK (or YCCK converted to CMYK) samples
  bool inverted = false;  // ... stored inverted, as Adobe (Photoshop) writes them
  ~JpegDecode() {
    if (created) jpeg_destroy_decompress(&cinfo);
  }
};

bool decode_jpeg_c(JpegDecode* d) {
  d->cinfo.err = jpeg_std_error(&d->errors.manager);
  d->errors.manager.error_exit = error_exit_to_jump;
  d->errors.manager.emit_message = emit_message_strict;
  if (setjmp(d->errors.jump)) return false;
  jpeg_create_decompress(&d->cinfo);
  d->created = true;
  jpeg_mem_src(&d->cinfo, d->bytes, d->size);
  jpeg_read_header(&d->cinfo, TRUE);
  switch (d->cinfo.jpeg_color_space) {
    case JCS_GRAYSCALE:
      d->cinfo.out_color_space = JCS_GRAYSCALE;
      break;
    case JCS_CMYK:
    case JCS_YCCK:  // libjpeg converts YCCK to CMYK
      d->cinfo.out_color_space = JCS_CMYK;
      d->cmyk = true;
      d->inverted = d->cinfo.saw_Adobe_marker;
      break;
    default:  // YCbCr, RGB
      d->cinfo.out_color_space = JCS_RGB;
      break;
  }
  jpeg_start_decompress(&d->cinfo);
  const JDIMENSION width = d->cinfo.output_width, height = d->cinfo.output_height;
  const int components = d->cinfo.output_components;
  if (width == 0 || height == 0) {
    std::snprintf(d->errors.message, sizeof d->errors.message, "the image has no pixels");
    return false;
  }
  const std::size_t row_bytes = static_cast<std::size_t>(width) * components;
  if (row_bytes > image_detail::kMaxDecodedBytes / height) {
    std::snprintf(d->errors.message, sizeof d->errors.message,
                  "unsupported: the image is larger than 1 GiB decoded");
    return false;
  }
  d->out->width = static_cast<int>(width);
  d->out->height = static_cast<int>(height);
  d->out->channels = components;
  d->out->bit_depth = 8;
  d->out->data.resize(row_bytes * height);  // may throw bad_alloc: no libjpeg frame is active
  while (d->cinfo.output_scanline < height) {
    JSAMPROW row = d->out->data.data() + d->cinfo.output_scanline * row_bytes;
    jpeg_read_scanlines(&d->cinfo, &row, 1);
  }
  jpeg_finish_decompress(&d->cinfo);
  return true;
}

// Everything encode_jpeg_c touches, owned by the C++ caller.
struct JpegEncode {
  jpeg_compress_struct cinfo;
  JpegErrors errors;
  bool created = false;
  unsigned char* buffer = nullptr;  // jpeg_mem_dest's, malloc'd
  unsigned long size = 0;
  const Image* image = nullptr;
  int quality = 90;
  ~JpegEncode() {
    if (created) jpeg_destroy_compress(&cinfo);
    std::free(buffer);
  }
};

bool encode_jpeg_c(JpegEncode* e) {
  e->cinfo.err = jpeg_std_error(&e->errors.manager);
  e->errors.manager.error_exit = error_exit_to_jump;
  if (setjmp(e->errors.jump)) return false;
  jpeg_create_compress(&e->cinfo);
  e->created = true;
  jpeg_mem_dest(&e->cinfo, &e->buffer, &e->size);
  e->cinfo.image_width = static_cast<JDIMENSION>(e->image->width);
  e->cinfo.image_height = static_cast<JDIMENSION>(e->image->height);
  e->cinfo.input_components = e->image->channels;
  e->cinfo.in_color_space = e->image->channels == 1 ? JCS_GRAYSCALE : JCS_RGB;
  jpeg_set_defaults(&e->cinfo);
  jpeg_set_quality(&e->cinfo, e->quality, TRUE);
  jpeg_start_compress(&e->cinfo, TRUE);
  const std::size_t row_bytes = static_cast<std::size_t>(e->image->width) * e->image->channels;
  while (e->cinfo.next_scanline < e->cinfo.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(e->image->data.data() + e->cinfo.next_scanline * row_bytes);
    jpeg_write_scanlines(&e->cinfo, &row, 1);
  }
  jpeg_finish_compress(&e->cinfo);
  return true;
}

// CMYK samples to RGB. Adobe's files store 255 - ink, so there R = C * K / 255; plain
// CMYK stores the ink, R = (255 - C) * (255 - K) / 255.
Image cmyk_to_rgb(const Image& cmyk, bool inverted) {
  Image rgb;
  rgb.width = cmyk.width;
  rgb.height = cmyk.height;
  rgb.channels = 3;
  rgb.data.resize(static_cast<std::size_t>(cmyk.width) * cmyk.height * 3);
  const std::uint8_t* src = cmyk.data.data();
  std::uint8_t* dst = rgb.data.data();
  const std::size_t pixels = static_cast<std::size_t>(cmyk.width) * cmyk.height;
  for (std::size_t i = 0; i < pixels; ++i, src += 4, dst += 3) {
    const int k = inverted ? src[3] : 255 - src[3];
    for (int c = 0; c < 3; ++c) {
      const int v = inverted ? src[c] : 255 - src[c];
      dst[c] = static_cast<std::uint8_t>((v * k + 127) / 255);
    }
  }
  return rgb;
}

}  // namespace

namespace image_detail {

bool looks_like_jpeg(std::string_view bytes) {
  return bytes.size() >= 3 && static_cast<unsigned char>(bytes[0]) == 0xFF &&
         static_cast<unsigned char>(bytes[1]) == 0xD8 &&
         static_cast<unsigned char>(bytes[2]) == 0xFF;
}

Image decode_jpeg(std::string_view bytes, std::string_view what) {
  Image image;
  JpegDecode d;
  d.bytes = reinterpret_cast<const unsigned char*>(bytes.data());
  d.size = static_cast<unsigned long>(bytes.size());
  d.out = &image;
  if (!decode_jpeg_c(&d))
    throw std::runtime_error(std::string(what) + ": not a readable JPEG: " + d.errors.message);
  if (d.cmyk) return cmyk_to_rgb(image, d.inverted);
  return image;
}

}  // namespace image_detail

std::string encode_jpeg(const Image& image, int quality) {
  if (quality < 1 || quality > 100)
    throw std::invalid_argument("encode_jpeg: quality must be 1-100, got " +
                                std::to_string(quality));
  if (image.empty() || image.data.size() != static_cast<std::size_t>(image.width) * image.height *
                                                image.channels * (image.bit_depth / 8))
    throw std::invalid_argument("encode_jpeg: empty or inconsistent image");
  if (image.bit_depth != 8 || (image.channels != 1 && image.channels != 3))
    return encode_jpeg(to_rgb8(image), quality);
  JpegEncode e;
  e.image = &image;
  e.quality = quality;
  if (!encode_jpeg_c(&e)) throw std::runtime_error(std::string("encode_jpeg: ") + e.errors.message);
  return std::string(reinterpret_cast<const char*>(e.buffer), e.size);
}

}  // namespace rar
