// Derived pictures of an item, as the VLM sees them: manual pages (poppler) and a labelled
// parts-overview image (assimp meshes rendered offscreen with OSMesa, labelled with OpenCV).
// Those libraries are in plugins, loaded only when a page or an overview has to be made
// (not found in the work dir): librar_pdf.so (poppler), librar_render.so (OSMesa, OpenCV),
// librar_mesh_io.so (assimp); see docs/ASSETS.md. A missing plugin is a std::runtime_error
// naming the command, the plugin and the paths tried (include/rar/plugin.hpp).
//
// Everything is written under a work dir and addressed by the content hash of its inputs
// plus the parameters that shape it, so a changed PDF, mesh or flag never reuses a stale
// file and a second run with the same inputs renders nothing:
//   <work>/pages/<sha256(pdf)[:16]>-<dpi>dpi-<format>/page-NNN.{png,jpg,txt} + manifest.json
//   <work>/overviews/<sha256(mesh hashes + options)[:16]>.png
//
// Errors in one item's files (an unreadable, encrypted or truncated PDF; a missing or
// corrupt mesh) are reported in that item's result and never stop the other items.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "rar/dataset.hpp"

namespace rar {

// ---------------------------------------------------------------------------------------
// Manual pages

enum class ImageFormat { png, jpeg };
const char* image_format_name(ImageFormat f);          // "png" / "jpeg"
ImageFormat parse_image_format(const std::string& s);  // throws std::invalid_argument

struct PageRenderOptions {
  int dpi = 100;
  ImageFormat format = ImageFormat::png;
  int jpeg_quality = 90;  // used when format == jpeg
  unsigned workers = 0;   // threads rendering pages; 0 = hardware concurrency
  // Called after each page rendered by this call with (pages done, pages to render), from
  // the worker threads, one call at a time. For progress display only.
  std::function<void(int, int)> on_page;
};

// One rendered page of an item's manuals.
struct ManualPage {
  int index = 0;                    // 0-based across all of the item's manuals, in order
  std::filesystem::path pdf;        // the manual it comes from (0.pdf, 1.pdf, ...)
  int manual = 0;                   // which manual: 0 for 0.pdf, 1 for 1.pdf
  int page_in_pdf = 0;              // 0-based page number inside that PDF
  std::filesystem::path image;      // the rendered page (PNG or JPEG)
  std::filesystem::path text_file;  // the page's text beside the image (UTF-8)
  std::string text;                 // the same text, as poppler extracts it
  int width = 0, height = 0;        // image size in pixels
};

struct ManualPages {
  std::string item;                 // "Category/name"
  std::vector<ManualPage> pages;    // every page of every readable manual, in order
  std::vector<std::string> errors;  // one per unreadable manual: names file and item
  int rendered = 0;                 // pages rendered by this call
  int cached = 0;                   // pages found in the work dir
  bool ok() const { return errors.empty() && !pages.empty(); }
  // The first page of 0.pdf, or nullptr when 0.pdf could not be read.
  const ManualPage* cover() const;
};

// Renders (or finds in the cache) every page of every manual of each item. All pages of
// all items share one bounded pool of options.workers threads. Never throws for bad input
// files: those are reported in the item's `errors`, and its other manuals still render.
// Throws std::runtime_error only when the work dir cannot be written, and
// rar::plugin::LoadError when a page must be rendered and librar_pdf.so cannot be loaded.
std::vector<ManualPages> render_manual_pages(const std::vector<const Item*>& items,
                                             const std::filesystem::path& work_dir,
                                             const PageRenderOptions& options = {});
ManualPages render_manual_pages(const Item& item, const std::filesystem::path& work_dir,
                                const PageRenderOptions& options = {});

// Number of pages poppler reads in a PDF; throws std::runtime_error naming the file when
// it cannot be opened (missing, not a PDF, truncated, encrypted), rar::plugin::LoadError
// when librar_pdf.so cannot be loaded.
int pdf_page_count(const std::filesystem::path& pdf);

// ---------------------------------------------------------------------------------------
// Parts overview
//
// One tile per part in a grid that adapts to n (ceil(sqrt(n)) columns). Each part is drawn
// from the same fixed three-quarter view (azimuth 35 deg, elevation 25 deg, in the item's
// shared frame) and FITTED to fill its own tile, so small parts stay legible; relative size
// is kept by a size bar under each drawing whose length is the part's largest extent over
// the item's largest part extent, with that extent in cm. Shading is Lambert (one key
// light + ambient, flat face normals) with black silhouette and crease outlines. Under
// each tile the label "part_i". A missing or unreadable mesh gives a hatched tile labelled
// "part_i: mesh missing" and a warning. Same inputs and options give identical PNG bytes
// on the same machine (deterministic software rasterizer, no timestamps in the PNG).

struct OverviewOptions {
  int tile_px = 256;     // drawing area per part (square), in output pixels
  int supersample = 2;   // render at tile_px * supersample, then area-downscale
  bool size_bar = true;  // relative-size bar + extent in cm under each drawing
};

// Where each part's tile lies in the overview image (for tests and for anyone cropping).
struct OverviewLayout {
  int columns = 0, rows = 0;
  int width = 0, height = 0;  // whole image
  struct Tile {
    int x = 0, y = 0;              // top-left of the tile in the image
    int draw_size = 0;             // square drawing area at (x, y)
    int label_y = 0, label_h = 0;  // the label strip below the drawing (incl. size bar)
  };
  std::vector<Tile> tiles;  // index = part id
};
OverviewLayout overview_layout(int parts_ct, const OverviewOptions& options = {});

struct PartsOverview {
  std::string item;
  std::filesystem::path image;         // PNG in the work dir; empty when none could be written
  std::vector<std::string> warnings;   // one per placeholder tile, naming item, part, file
  std::vector<int> placeholder_parts;  // part ids drawn as "mesh missing"
  bool cached = false;                 // found in the work dir, nothing rendered
};

// Renders (or finds in the cache) the labelled overview of one item. Throws
// std::runtime_error only when the work dir cannot be written or no GL context exists, and
// rar::plugin::LoadError when it must draw and librar_render.so or librar_mesh_io.so
// cannot be loaded (never a placeholder for that).
PartsOverview render_parts_overview(const Item& item, const std::filesystem::path& work_dir,
                                    const OverviewOptions& options = {});

// The overviews of many items (what `rar-eval prepare` renders), items on a bounded pool of
// `workers` threads (0 = hardware concurrency). An item whose overview cannot be made is
// reported in its result and never stops the others; a plugin that cannot be loaded
// (rar::plugin::LoadError) is thrown, since it fails every item alike.
struct OverviewBatchOptions {
  OverviewOptions overview;
  unsigned workers = 0;
  // Called after each item with (items done, items, items failed), from the worker
  // threads, one call at a time. For progress display only.
  std::function<void(int, int, int)> on_item;
};

struct OverviewResult {
  PartsOverview overview;  // as render_parts_overview gives it; empty when the item failed
  std::string error;       // "<item>: overview: <why>" when it failed
  double seconds = 0;      // wall time spent on the item
  bool ok() const { return error.empty(); }
};

// One result per item, in the order of `items`.
std::vector<OverviewResult> render_overviews(const std::vector<const Item*>& items,
                                             const std::filesystem::path& work_dir,
                                             const OverviewBatchOptions& options = {});

// The work dir's index (<work>/index.json, docs/FORMATS.md "Work-dir index"): for each item
// the files made for it, as paths relative to the work dir, so that readers such as
// `rar-eval view` find an item's overview and pages without rendering anything. Written
// by the run's MaterialSource and by prepare_assets; updated in place, merged under a
// lock so that processes sharing a work dir keep each other's entries.
struct WorkIndexEntry {
  std::filesystem::path overview;            // empty when none was made
  std::vector<std::filesystem::path> pages;  // page images in order (page 0 the cover)
};
using WorkIndex = std::map<std::string, WorkIndexEntry>;  // item id -> its files
inline constexpr int kWorkIndexVersion = 1;
// Merges `entries` into <work_dir>/index.json: an entry's non-empty overview and pages
// replace the recorded ones. Paths under work_dir are stored relative to it.
void update_work_index(const std::filesystem::path& work_dir, const WorkIndex& entries);
// The index, with paths made absolute under work_dir; empty when there is none. Throws
// rar::DataError naming the file and field of a malformed one.
WorkIndex read_work_index(const std::filesystem::path& work_dir);

// ---------------------------------------------------------------------------------------
// Preparing the work dir: `rar-eval prepare`, and `run`'s main job with no model

struct PrepareOptions {
  bool pages = true, overviews = true;
  int dpi = 100;
  ImageFormat format = ImageFormat::png;
  int tile_px = 256;
  unsigned workers = 0;           // 0 = hardware concurrency
  std::string progress = "auto";  // auto, bar or plain (rar::progress_style)
  bool quiet = false;
};

struct PrepareSummary {
  int failed_items = 0;            // items with an unreadable manual or overview (logged)
  std::vector<std::string> lines;  // the step times, one line per step, for stderr
};

// Pages and overviews of `items` into work_dir (content-addressed: what is there is not
// rendered again), with one progress display per step, and <work>/index.json updated. An
// item that fails is logged and counted, and every other item is still written.
PrepareSummary prepare_assets(const std::vector<const Item*>& items,
                              const std::filesystem::path& work_dir,
                              const PrepareOptions& options = {});

}  // namespace rar
