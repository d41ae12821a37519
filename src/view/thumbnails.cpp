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
  const std::string settings = "-" + std::to_string(px) + "q" + std::to_string(quality);
  parallel_for(images.size(), workers, [&](std::size_t i) {
    Thumbnail& t = images[i];
    try {
      t.key = sha256_file(t.source) + settings;
      t.thumb = cache_dir / (t.key + ".jpg");
      std::error_code ec;
      if (fs::is_regular_file(t.thumb, ec)) return;
      Image img = to_rgb8(read_image(t.source));
      const int longest = std::max(img.width, img.height);
      if (longest > px) {
        const double s = static_cast<double>(px) / longest;
        img = resize_area(img, std::max(1, static_cast<int>(std::lround(img.width * s))),
                          std::max(1, static_cast<int>(std::lround(img.height * s))));
      }
      write_jpeg(t.thumb, img, quality);
      t.made = true;
    } catch (const std::exception& e) {
      t.thumb.clear();
      t.error = e.what();
    }
  });
}

}  // namespace rar::view
