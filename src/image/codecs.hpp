// What image.cpp needs from png.cpp and jpeg.cpp: the decoders behind decode_image. The
// encoders are the public rar::encode_png / rar::encode_jpeg.
#pragma once

#include <cstddef>
#include <string_view>

#include "rar/image.hpp"

namespace rar::image_detail {

// Signatures: PNG's eight bytes, JPEG's SOI marker followed by the start of a marker.
bool looks_like_png(std::string_view bytes);
bool looks_like_jpeg(std::string_view bytes);

// Throw std::runtime_error("<what>: <reason>").
Image decode_png(std::string_view bytes, std::string_view what);
Image decode_jpeg(std::string_view bytes, std::string_view what);

// The largest decoded image accepted (bytes of pixels), so that a corrupt header cannot ask
// for terabytes: 1 GiB, a 16-bit RGBA image of 11k x 11k.
inline constexpr std::size_t kMaxDecodedBytes = std::size_t{1} << 30;

}  // namespace rar::image_detail
