// JPEG thumbnails of the images the site shows, content-addressed in the work dir
// (rar/image.hpp: libpng/libjpeg, no OpenCV).
#include <algorithm>
#include <cmath>
#include <system_error>

#include "rar/file_hashes.hpp"
#include "rar/image.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"

namespace rar::view {

namespace fs = std::filesystem;

void make_thumbnails(std::vector<Thumbnail>& images, const fs::path& work_dir, int px, int quality,
                     unsigned workers) {
  fs::create_directories(thumbnail_cache_dir(work_dir));
  FileHashCache& hashes = FileHashCache::of_work_dir(work_dir);
  parallel_for(images.size(), workers, [&](std::size_t i) {
    Thumbnail& t = images[i];
    try {
      // The cache layout and key are the image stage's (rar::thumbnail_key), which the
      // assets stage fills as it writes pages and overviews.
      const std::string sha = hashes.sha256(t.source);
      t.key = thumbnail_key(sha, px, quality);
      t.thumb = thumbnail_path(work_dir, sha, px, quality);
      std::error_code ec;
      if (fs::is_regular_file(t.thumb, ec)) return;  // cached: the source is not decoded
      t.made = write_thumbnail(t.thumb, read_image(t.source), px, quality);
    } catch (const std::exception& e) {
      t.thumb.clear();
      t.error = e.what();
    }
  });
  hashes.save();
}

}  // namespace rar::view
