// Image re-encoding for requests, through the image stage (libpng / libjpeg-turbo).
#include <algorithm>
#include <stdexcept>

#include "rar/image.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar {

std::pair<std::string, std::string> encode_image(const std::filesystem::path& path,
                                                 const ImageOptions& options) {
  const bool png = options.format == "png";
  if (!png && options.format != "jpeg" && options.format != "jpg")
    throw std::invalid_argument("image format must be jpeg or png, not '" + options.format + "'");
  // 8-bit RGB: 16-bit scaled, grey expanded, transparent backgrounds (rendered parts) made
  // white, as a viewer would show them. Throws naming the file when it is not a PNG or JPEG.
  Image img = to_rgb8(read_image(path));
  const int longer = std::max(img.width, img.height);
  if (options.max_side > 0 && longer > options.max_side) {
    const double scale = static_cast<double>(options.max_side) / longer;
    img = resize_area(img, std::max(1, static_cast<int>(img.width * scale + 0.5)),
                      std::max(1, static_cast<int>(img.height * scale + 0.5)));
  }
  try {
    if (png) return {"image/png", encode_png(img, 6)};
    return {"image/jpeg", encode_jpeg(img, options.quality)};
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot encode image " + path.string() + ": " + e.what());
  }
}

}  // namespace rar
