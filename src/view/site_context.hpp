// What the viewer's pages share (internal to the view stage): the inputs and context of a
// site build, and the helpers every page uses. One file per page kind: item_page.cpp,
// run_page.cpp, compare_page.cpp; site.cpp builds the site and its index.
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "rar/assets.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/runner.hpp"
#include "rar/view.hpp"

namespace rar::view::detail {

namespace fs = std::filesystem;
using json = nlohmann::json;

// What an image file of the work dir is, from the work-dir index.
struct ImageOrigin {
  std::string item;
  int page = -1;  // -1: the item's overview
};

// One results dir given to the viewer.
struct RunInput {
  fs::path dir;            // the directory (or the file) as given
  std::string id, source;  // source: the results dir's name (no absolute path in a page)
  fs::path file;           // its results.jsonl, absolute
  ResultsFile results;
  std::vector<Run> runs;  // the report's reading of it
  std::size_t floors = 0;
  Report report;
  std::string started;  // the first run line's started_at
};

// Everything the item pages need, shared read-only by the workers.
struct SiteContext {
  const Dataset& dataset;
  const SiteOptions& options;
  const Templates& templates;
  fs::path out;
  WorkIndex index;
  std::unordered_map<std::string, ImageOrigin> origin_by_tail;
  std::map<fs::path, Thumbnail> thumbs;  // by source path, after make_thumbnails
  // Where a prompt's images may be read from (canonical): the work dir and the dataset.
  // A results line is untrusted: its prompt may name any file ("/private/photo.png"),
  // which the site would otherwise thumbnail and copy for anyone who opens it.
  std::vector<fs::path> image_roots;
  std::set<fs::path> foreign;  // prompt images outside them, as resolved: never read
};

// One side of a comparison: a run's predictions for a config (or a floor), where its lines
// are and where its item pages are, relative to the comparison page.
struct Side {
  std::string label;
  const Run* run = nullptr;
  const ResultsFile* results = nullptr;
  std::string items_href;  // "../items/" or "../../OTHER/items/"
};

// The tree section of a tree line's item page (tree_view.cpp): {"svg" (the predicted and
// true trees side by side, matched sub-assemblies marked), "has_svg", "facts" (the tree
// metrics), "problems", "has_problems"}.
json tree_section(const SiteContext& c, const Item& item, const ResultLine& line);

// Pages are generated files, rewritten whole on every run: a plain write, no fsync.
void write_page(const fs::path& p, const std::string& html);
// A relative link from a page in `from_dir` to `target` (both absolute), '/'-separated.
std::string link(const fs::path& from_dir, const fs::path& target);
json crumb(const std::string& href, const std::string& label);
std::string num(double x);       // 0.000
std::string duration(double s);  // "12.3 s", "4.5 min", "1.25 h"
// The last two components of a path: the work dir's files are content-addressed by their
// directory or file name, so this finds a file recorded under another work-dir location.
std::string tail(const fs::path& p);

// Whether `p` is a file under one of the image roots, by canonical paths.
bool from_this_run(const SiteContext& c, const fs::path& p);
// An image as a page shows it (thumbnail and full image); null when it could not be read.
json image_model(const SiteContext& c, const fs::path& page_dir, const fs::path& source);
// The images a line's prompt holds, in order.
std::vector<fs::path> prompt_images(const ResultLine& line);
// A recorded image path, or the same content-addressed file under the work dir's index.
fs::path resolve_image(const SiteContext& c, const fs::path& recorded);
std::string image_caption(const SiteContext& c, const fs::path& p);
// The item a recorded image came from, or "" when the work index does not know the file.
std::string image_item(const SiteContext& c, const fs::path& p);
// What the retriever said of an item: "BM25 12.3", "CLIP distance 0.41".
std::string hit_label(const RecordedHit& h);

// The sim episode log of an item in a results dir (`rar-eval sim --out` into it or its
// sim/), or empty.
fs::path find_episode(const fs::path& results_dir, const std::string& item);

std::string edges_text(const EdgeSet& edges);
EdgeSet intersect(const EdgeSet& a, const EdgeSet& b);
EdgeSet minus(const EdgeSet& a, const EdgeSet& b);
std::string item_page_name(const std::string& config, const std::string& item);
std::string compare_page_name(const std::string& a, const std::string& b);

// The pages (item_page.cpp, compare_page.cpp, run_page.cpp).
std::string item_page(const SiteContext& c, const RunInput& run, const ResultLine& line,
                      const Item& item, const fs::path& page_dir);
std::string compare_page(const SiteContext& c, const RunInput& run, const Side& a, const Side& b);
std::string run_page(const SiteContext& c, const RunInput& run, const fs::path& run_dir,
                     const std::vector<std::pair<std::string, std::string>>& plots,
                     const std::map<std::pair<std::string, std::string>, std::string>& compare,
                     const json& cross_run_pairs, const std::string& served);

}  // namespace rar::view::detail
