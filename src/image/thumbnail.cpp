// The work dir's thumbnail cache (image.hpp): one place for its layout and its key, used
// by the assets stage when it writes pages and overviews and by the view stage.
#include <algorithm>
#include <cmath>
#include <system_error>

#include "rar/image.hpp"
#include "rar/util.hpp"

namespace rar {

namespace fs = std::filesystem;

fs::path thumbnail_cache_dir(const fs::path& work_dir) { return work_dir / "view-thumbs"; }

std::string thumbnail_key(const std::string& source_sha256, int px, int quality) {
  return source_sha256 + "-" + std::to_string(px) + "q" + std::to_string(quality);
}

fs::path thumbnail_path(const fs::path& work_dir, const std::string& source_sha256, int px,
                        int quality) {
  return thumbnail_cache_dir(work_dir) / (thumbnail_key(source_sha256, px, quality) + ".jpg");
}

Image thumbnail_of(const Image& image, int px) {
  Image img = to_rgb8(image);
  const int longest = std::max(img.width, img.height);
  if (longest <= px) return img;
  const double s = static_cast<double>(px) / longest;
  return resize_area(img, std::max(1, static_cast<int>(std::lround(img.width * s))),
                     std::max(1, static_cast<int>(std::lround(img.height * s))));
}

bool write_thumbnail(const fs::path& file, const Image& source, int px, int quality) {
  std::error_code ec;
  if (fs::is_regular_file(file, ec)) return false;
  fs::create_directories(file.parent_path());
  write_jpeg(file, thumbnail_of(source, px), quality);
  return true;
}

bool cache_thumbnail(const fs::path& work_dir, std::string_view encoded, std::string_view what,
                     int px, int quality) {
  const fs::path file = thumbnail_path(work_dir, sha256_hex(encoded), px, quality);
  std::error_code ec;
  if (fs::is_regular_file(file, ec)) return false;
  return write_thumbnail(file, decode_image(encoded, what), px, quality);
}

}  // namespace rar
