// The static sample viewer (`rar-eval view`, `report --html`): HTML pages that show, for
// every run given, its tables (the report's, beside the floors and the paper), its plots,
// every (config, item) line with the overview the model saw, the retrieved material, the
// prompt as sent, the raw answer and the predicted and true graphs, and side-by-side
// comparisons of two configs. The site is read from file:// with no server and no network;
// its layout (ids, classes, data attributes the browser tests rely on) is docs/FORMATS.md,
// "Viewer site".
//
//   rar::view::SiteOptions o;
//   o.work_dir = "rar-work";                       // index.json and the thumbnail cache
//   auto stats = rar::view::write_site({"results/gpt4o"}, dataset, "site", o);
//
// Every value taken from a results file is untrusted and reaches the HTML through the
// escaping template engine (render_html_template) exactly once; page text is in
// templates/view/*.mustache, none in C++.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"

namespace rar::view {

// The page templates of templates/view/ (every *.mustache, view.css, view.js), loaded once.
class Templates {
 public:
  // Throws rar::DataError naming the dir or the file that is missing.
  static Templates load(const std::filesystem::path& dir);
  // Renders the page template `name` ("index", "run", "item", "compare", or a partial such
  // as "graph" or "table") with `model`; every other template is a partial it may include.
  std::string render(const std::string& name, const nlohmann::json& model) const;

 private:
  std::map<std::string, std::string> files_;  // "index" -> text; "view.css" -> text
};

// Where the page templates are: $RAR_VIEW_TEMPLATES_DIR, else view/ beside the binary, else
// ../share/rar-eval/view beside it (an install), else templates/view of the source tree.
std::filesystem::path default_templates_dir();

struct SiteOptions {
  std::filesystem::path work_dir = "rar-work";  // index.json; thumbnails cached in view-thumbs/
  std::filesystem::path templates_dir;          // empty: default_templates_dir()
  std::vector<std::string> floors = {"complete", "chain", "star"};
  int resamples = 1000;  // bootstrap resamples of the run pages' intervals
  std::uint64_t seed = 1;
  nlohmann::json paper;      // data/paper_results.json, or null to leave the paper out
  int thumb_px = 320;        // longest side of a thumbnail (rar::kThumbnailPx, which prepare makes)
  int thumb_quality = 80;    // rar::kThumbnailQuality
  bool copy_images = false;  // copy full images into OUT/images (a site that can be moved)
  bool plots = true;         // the report's PNG plots per run
  unsigned workers = 0;      // 0: hardware concurrency
  std::string title = "rar-eval runs";
};

struct SiteStats {
  int runs = 0, item_pages = 0, compare_pages = 0;
  int thumbnails = 0, thumbnails_made = 0;  // made: not found in the work-dir cache
  int missing_images = 0;                   // images a line names that are not on disk
};

// Writes the site into `out` (created): index.html, runs/RUNID/index.html, one page per
// (config, item) line in runs/RUNID/items/, comparison pages in runs/RUNID/compare/,
// thumbnails in thumbs/. Throws rar::DataError for a results dir that holds no line.
SiteStats write_site(const std::vector<std::filesystem::path>& results, const Dataset& dataset,
                     const std::filesystem::path& out, const SiteOptions& options);

// A file-name-safe, collision-free name for an id: its letters, digits, '.', '_' and '-'
// (others become '_'), then '-' and 8 hex digits of its SHA-256 when anything was replaced.
std::string slug(const std::string& id);

// The graph drawing of one item: its parts on one circle, the true and predicted edges as
// TP (in both), FP (predicted only) and FN (true only). A model for templates/view/graph.
nlohmann::json graph_model(const Item& item, const EdgeSet& predicted);

// Thumbnails: a JPEG of at most `px` on its longest side of each source image, cached in
// `cache_dir` under the SHA-256 of the source bytes and the settings (so re-runs find it
// and a changed image never reuses a stale one). Fills `thumb` (the cached file) and `key`
// for each source that could be read; a source that cannot be read gets an empty thumb and
// its error.
struct Thumbnail {
  std::filesystem::path source;
  std::string key;              // the content address: <sha256>-<px>q<quality>
  std::filesystem::path thumb;  // rar::thumbnail_path(work_dir, ...)
  std::string error;
  bool made = false;  // not found in the cache
};
// Finds or makes each image's thumbnail in the work dir's cache (rar::thumbnail_path); the
// sources' hashes come from the work dir's file-hash cache (rar/file_hashes.hpp).
void make_thumbnails(std::vector<Thumbnail>& images, const std::filesystem::path& work_dir, int px,
                     int quality, unsigned workers);

}  // namespace rar::view
