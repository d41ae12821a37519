// rar-eval prepare: renders (or finds cached) manual pages and parts overviews.
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>

#include "cli/commands.hpp"
#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/runner.hpp"

namespace rar::cli {
namespace {

struct PrepareOptions {
  std::string items = "all";
  int dpi = 100;
  std::string format = "png";
  unsigned jobs = 0;
  int tile_px = 256;
  bool pages = true;
  bool overviews = true;
};

// One progress line redrawn in place on a terminal; a log line every 10% otherwise.
class ProgressLine {
 public:
  ProgressLine(std::string what, bool quiet)
      : what_(std::move(what)), tty_(!quiet && ::isatty(STDERR_FILENO)), quiet_(quiet) {}

  void update(int done, int total, int failed) {
    if (quiet_ || total <= 0) return;
    if (tty_) {
      const int width = 30, filled = width * done / total;
      std::fprintf(stderr, "\r%s [%s%s] %d/%d%s", what_.c_str(), std::string(filled, '#').c_str(),
                   std::string(width - filled, '.').c_str(), done, total,
                   failed ? fmt::format(" ({} failed)", failed).c_str() : "");
      if (done == total) std::fputc('\n', stderr);
      std::fflush(stderr);
    } else if (done == total || done * 10 / total != (done - 1) * 10 / total) {
      spdlog::info("{}: {}/{}{}", what_, done, total,
                   failed ? fmt::format(" ({} failed)", failed) : "");
    }
  }

 private:
  std::string what_;
  bool tty_, quiet_;
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

int run_prepare(const GlobalOptions& g, const PrepareOptions& o) {
  const auto t_start = std::chrono::steady_clock::now();
  const Dataset ds = Dataset::load(data_dir(g));
  const std::vector<const Item*> items = ds.select(o.items);
  const double t_load = seconds_since(t_start);
  int failed_items = 0;

  std::vector<std::string> report;
  WorkIndex made;  // for <work>/index.json (rar-eval view finds images by it)
  if (o.pages) {
    PageRenderOptions po;
    po.dpi = o.dpi;
    po.format = parse_image_format(o.format);
    po.workers = o.jobs;
    ProgressLine progress("pages", g.quiet);
    po.on_page = [&](int done, int total) { progress.update(done, total, 0); };
    const auto t0 = std::chrono::steady_clock::now();
    const std::vector<ManualPages> pages = render_manual_pages(items, g.work, po);
    const double t = seconds_since(t0);
    int rendered = 0, cached = 0;
    for (const auto& r : pages) {
      rendered += r.rendered;
      cached += r.cached;
      for (const auto& e : r.errors) spdlog::error("{}", e);
      if (!r.ok()) ++failed_items;
      for (const auto& p : r.pages) made[r.item].pages.push_back(p.image);
      spdlog::debug("{}: {} pages, cover {}", r.item, r.pages.size(),
                    r.cover() ? r.cover()->image.string() : "none");
    }
    report.push_back(fmt::format(
        "pages      {:7.2f} s  {} items, {} pages ({} rendered, {} cached) at {} dpi {}; "
        "{} items with errors",
        t, items.size(), rendered + cached, rendered, cached, o.dpi, o.format, failed_items));
  }

  if (o.overviews) {
    OverviewBatchOptions oo;
    oo.overview.tile_px = o.tile_px;
    oo.workers = o.jobs;
    ProgressLine progress("overviews", g.quiet);
    oo.on_item = [&](int done, int total, int failed) { progress.update(done, total, failed); };
    const auto t0 = std::chrono::steady_clock::now();
    const std::vector<OverviewResult> overviews = render_overviews(items, g.work, oo);
    const double t = seconds_since(t0);
    int rendered = 0, cached = 0, placeholders = 0, failed = 0;
    for (std::size_t i = 0; i < items.size(); ++i) {
      const OverviewResult& r = overviews[i];
      if (!r.ok()) {
        spdlog::error("{}", r.error);
        ++failed;
        continue;
      }
      for (const auto& w : r.overview.warnings) spdlog::warn("{}", w);
      (r.overview.cached ? cached : rendered) += 1;
      if (!r.overview.image.empty()) made[items[i]->id()].overview = r.overview.image;
      placeholders += static_cast<int>(r.overview.placeholder_parts.size());
      spdlog::debug("{}: overview {} ({:.3f} s{})", items[i]->id(), r.overview.image.string(),
                    r.seconds, r.overview.cached ? ", cached" : "");
    }
    failed_items += failed;
    report.push_back(fmt::format(
        "overviews  {:7.2f} s  {} items ({} rendered, {} cached), {} placeholder tiles, {} failed",
        t, items.size(), rendered, cached, placeholders, failed));
  }

  update_work_index(g.work, made);
  if (!g.quiet) {
    std::fprintf(stderr, "prepare: work dir %s\n", g.work.string().c_str());
    std::fprintf(stderr, "load       %7.2f s  %zu items\n", t_load, items.size());
    for (const auto& line : report) std::fprintf(stderr, "%s\n", line.c_str());
    std::fprintf(stderr, "total      %7.2f s\n", seconds_since(t_start));
  }
  // Every other item was written; the failures are data errors (exit 3).
  return failed_items ? kData : kOk;
}

}  // namespace

int prepare_assets(const GlobalOptions& g, const std::string& items) {
  PrepareOptions o;
  o.items = items;
  return run_prepare(g, o);
}

void add_prepare_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<PrepareOptions>();
  CLI::App* cmd = app.add_subcommand(
      "prepare",
      "Render manual pages (+ their text) and labelled parts overviews into the work dir.\n"
      "Content-addressed: a second run with the same inputs and flags renders nothing.");
  cmd->add_option("--items", o->items, "Comma-separated item ids (Category/name), or all")
      ->capture_default_str();
  cmd->add_option("--dpi", o->dpi, "Page resolution")
      ->check(CLI::Range(10, 1200))
      ->capture_default_str();
  cmd->add_option("--format", o->format, "Page image format")
      ->check(CLI::IsMember({"png", "jpeg"}))
      ->capture_default_str();
  cmd->add_option("-j,--jobs", o->jobs, "Worker threads (0 = all cores)")->capture_default_str();
  cmd->add_option("--tile", o->tile_px, "Overview tile size in pixels")
      ->check(CLI::Range(64, 2048))
      ->capture_default_str();
  cmd->add_flag("!--no-pages", o->pages, "Skip manual pages");
  cmd->add_flag("!--no-overviews", o->overviews, "Skip parts overviews");
  cmd->callback([&g, o] {
    const int rc = run_prepare(g, *o);
    if (rc != kOk) throw CLI::RuntimeError(rc);
  });
}

}  // namespace rar::cli
