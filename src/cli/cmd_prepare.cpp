// rar-eval prepare: renders (or finds cached) manual pages and parts overviews.
#include <chrono>
#include <cstdio>

#include "cli/commands.hpp"
#include "rar/assets.hpp"
#include "rar/dataset.hpp"

namespace rar::cli {
namespace {

struct PrepareFlags {
  std::string items = "all";
  std::string format = "png";
  PrepareOptions o;
};

int run_prepare(const GlobalOptions& g, PrepareFlags& f) {
  const auto start = std::chrono::steady_clock::now();
  auto seconds = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  const Dataset ds = Dataset::load(data_dir(g));
  const std::vector<const Item*> items = ds.select(f.items);
  const double t_load = seconds();
  f.o.format = parse_image_format(f.format);  // the flag's check admits only these
  f.o.quiet = g.quiet;
  const PrepareSummary summary = prepare_assets(items, g.work, f.o);
  if (!g.quiet) {
    std::fprintf(stderr, "prepare: work dir %s\n", g.work.string().c_str());
    std::fprintf(stderr, "load       %7.2f s  %zu items\n", t_load, items.size());
    for (const auto& line : summary.lines) std::fprintf(stderr, "%s\n", line.c_str());
    std::fprintf(stderr, "total      %7.2f s\n", seconds());
  }
  // Every other item was written; the failures are data errors (exit 3).
  return summary.failed_items ? kData : kOk;
}

}  // namespace

void add_prepare_command(CLI::App& app, GlobalOptions& g) {
  auto f = std::make_shared<PrepareFlags>();
  CLI::App* cmd = app.add_subcommand(
      "prepare",
      "Render manual pages (+ their text) and labelled parts overviews into the work dir.\n"
      "Content-addressed: a second run with the same inputs and flags renders nothing.");
  cmd->add_option("--items", f->items, "Comma-separated item ids (Category/name), or all")
      ->capture_default_str();
  cmd->add_option("--dpi", f->o.dpi, "Page resolution")
      ->check(CLI::Range(10, 1200))
      ->capture_default_str();
  cmd->add_option("--format", f->format, "Page image format")
      ->check(CLI::IsMember({"png", "jpeg"}))
      ->capture_default_str();
  cmd->add_option("-j,--jobs", f->o.workers, "Worker threads (0 = all cores)")
      ->capture_default_str();
  cmd->add_option("--tile", f->o.tile_px, "Overview tile size in pixels")
      ->check(CLI::Range(64, 2048))
      ->capture_default_str();
  cmd->add_option("--progress", f->o.progress, "auto (bar on a terminal), bar or plain")
      ->check(CLI::IsMember({"auto", "bar", "plain"}))
      ->capture_default_str();
  cmd->add_flag("!--no-pages", f->o.pages, "Skip manual pages");
  cmd->add_flag("!--no-overviews", f->o.overviews, "Skip parts overviews");
  cmd->callback([&g, f] {
    const int rc = run_prepare(g, *f);
    if (rc != kOk) throw CLI::RuntimeError(rc);
  });
}

}  // namespace rar::cli
