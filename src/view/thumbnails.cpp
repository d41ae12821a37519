// JPEG thumbnails of the images the site shows, content-addressed in the work dir
// (rar/image.hpp: libpng/libjpeg, no OpenCV).
#include <algorithm>
#include <cmath>
#include <system_error>

#include "rar/image.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"

namespace rar::view {

namespace fs = std::filesystem;

void make_thumbnails(std::vector<Thumbnail>& images, const fs::path& cache_dir, int px, int quality,
                     unsigned workers) {
  fs::create_directories(cache_dir);
  parallel_for(images.size(), workers, [&](std::size_t i) {
    Thumbnail& t = images[i];
    try {
      // The cache layout and key are the image stage's (rar::thumbnail_key), which the
      // assets stage fills as it writes pages and overviews.
      t.key = thumbnail_key(sha256_file(t.source), px, quality);
      t.thumb = cache_dir / (t.key + ".jpg");
      std::error_code ec;
      if (fs::is_regular_file(t.thumb, ec)) return;  // cached: the source is not decoded
      t.made = write_thumbnail(t.thumb, read_image(t.source), px, quality);
    } catch (const std::exception& e) {
      t.thumb.clear();
      t.error = e.what();
    }
  });
}

}  // namespace rar::view
