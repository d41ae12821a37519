// prepare_assets: the pages and overviews steps with their progress and step times.
#include <fmt/format.h>

#include <chrono>

#include "rar/assets.hpp"
#include "rar/log.hpp"
#include "rar/progress.hpp"

namespace rar {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Pages of every item; their files into `made`. Returns the items with errors.
int prepare_pages(const std::vector<const Item*>& items, const std::filesystem::path& work,
                  const PrepareOptions& o, WorkIndex& made, std::vector<std::string>& lines) {
  PageRenderOptions po;
  po.dpi = o.dpi;
  po.format = o.format;
  po.workers = o.workers;
  std::unique_ptr<ProgressBar> bar;
  po.on_page = [&](int done, int total) {
    if (!bar)
      bar = std::make_unique<ProgressBar>("pages", total, progress_style(o.progress, o.quiet));
    bar->update(done, "");
  };
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<ManualPages> pages = render_manual_pages(items, work, po);
  bar.reset();
  const double t = seconds_since(t0);
  int rendered = 0, cached = 0, failed = 0;
  for (const auto& r : pages) {
    rendered += r.rendered;
    cached += r.cached;
    for (const auto& e : r.errors) rar::log::error("{}", e);
    if (!r.ok()) ++failed;
    for (const auto& p : r.pages) made[r.item].pages.push_back(p.image);
  }
  lines.push_back(
      fmt::format("pages      {:7.2f} s  {} items, {} pages ({} rendered, {} cached) at {} dpi {}; "
                  "{} items with errors",
                  t, items.size(), rendered + cached, rendered, cached, o.dpi,
                  image_format_name(o.format), failed));
  return failed;
}

// Overviews of every item; their files into `made`. Returns the items that failed.
int prepare_overviews(const std::vector<const Item*>& items, const std::filesystem::path& work,
                      const PrepareOptions& o, WorkIndex& made, std::vector<std::string>& lines) {
  OverviewBatchOptions oo;
  oo.overview.tile_px = o.tile_px;
  oo.workers = o.workers;
  ProgressBar bar("overviews", static_cast<int>(items.size()), progress_style(o.progress, o.quiet));
  oo.on_item = [&](int done, int, int failed) {
    bar.update(done, failed ? fmt::format("({} failed)", failed) : "");
  };
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<OverviewResult> overviews = render_overviews(items, work, oo);
  const double t = seconds_since(t0);
  int rendered = 0, cached = 0, placeholders = 0, failed = 0;
  for (std::size_t i = 0; i < items.size(); ++i) {
    const OverviewResult& r = overviews[i];
    if (!r.ok()) {
      rar::log::error("{}", r.error);
      ++failed;
      continue;
    }
    for (const auto& w : r.overview.warnings) rar::log::warn("{}", w);
    (r.overview.cached ? cached : rendered) += 1;
    if (!r.overview.image.empty()) made[items[i]->id()].overview = r.overview.image;
    placeholders += static_cast<int>(r.overview.placeholder_parts.size());
  }
  lines.push_back(fmt::format(
      "overviews  {:7.2f} s  {} items ({} rendered, {} cached), {} placeholder tiles, {} failed", t,
      items.size(), rendered, cached, placeholders, failed));
  return failed;
}

}  // namespace

PrepareSummary prepare_assets(const std::vector<const Item*>& items,
                              const std::filesystem::path& work_dir, const PrepareOptions& o) {
  PrepareSummary out;
  WorkIndex made;  // for <work>/index.json (rar-eval view finds images by it)
  if (o.pages) out.failed_items += prepare_pages(items, work_dir, o, made, out.lines);
  if (o.overviews) out.failed_items += prepare_overviews(items, work_dir, o, made, out.lines);
  update_work_index(work_dir, made);
  return out;
}

}  // namespace rar
