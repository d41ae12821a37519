// rar-eval view: the static sample viewer, a site of HTML pages over results dirs.
#include <chrono>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/report.hpp"
#include "rar/view.hpp"

namespace rar::cli {
namespace {

struct ViewCliOptions {
  std::vector<std::filesystem::path> results;
  std::filesystem::path out = "rar-view";
  std::string floors = "complete,chain,star";
  std::string paper;
  view::SiteOptions site;
};

void run_view(const GlobalOptions& g, ViewCliOptions& o) {
  if (o.site.resamples < 1) throw CLI::ValidationError("--resamples", "must be at least 1");
  if (o.site.thumb_px < 16) throw CLI::ValidationError("--thumb-px", "must be at least 16");
  const auto t0 = std::chrono::steady_clock::now();
  Dataset ds = Dataset::load(data_dir(g));
  o.site.work_dir = g.work;
  o.site.floors.clear();
  for (const auto& f : split_list(o.floors))
    if (f != "none") o.site.floors.push_back(f);
  o.site.paper = load_paper_figures(o.paper);
  const view::SiteStats s = view::write_site(o.results, ds, o.out, o.site);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rar::log::info(
      "wrote {}/index.html: {} runs, {} item pages, {} comparison pages, {} thumbnails ({} made, "
      "the rest cached), {} images missing; {:.2f} s",
      o.out.string(), s.runs, s.item_pages, s.compare_pages, s.thumbnails, s.thumbnails_made,
      s.missing_images, secs);
}

}  // namespace

void add_view_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<ViewCliOptions>();
  auto* cmd = app.add_subcommand(
      "view",
      "Write a static site over results dirs, read from file:// with no server or network: an "
      "index of the runs, a page per run (the report's tables, plots, paired tests, a sortable "
      "and filterable item table), a page per (config, item) line (the overview the model saw, "
      "the retrieved pages, the prompt as sent, the raw answer, predicted and true graphs in "
      "SVG, metrics and cost, the sim episode when there is one) and comparison pages of two "
      "configs. Images come from the work dir (its index.json, written by prepare and run) as "
      "JPEG thumbnails cached in <work>/view-thumbs; full images are linked in the work dir "
      "unless --copy-images. Layout: docs/FORMATS.md, \"Viewer site\".");
  cmd->add_option("results", o->results, "Results dirs of rar-eval run (or results.jsonl files)")
      ->required()
      ->type_name("DIR...");
  cmd->add_option("-o,--out", o->out, "Directory of the site")
      ->capture_default_str()
      ->type_name("DIR");
  cmd->add_option("--floors", o->floors, "Offline predictors scored beside each run (or none)")
      ->capture_default_str();
  cmd->add_option("--resamples", o->site.resamples, "Bootstrap resamples of the intervals")
      ->capture_default_str();
  cmd->add_option("--seed", o->site.seed, "Seed of the resampling")->capture_default_str();
  cmd->add_option("--paper", o->paper,
                  "The paper's published figures (default data/paper_results.json), or none")
      ->type_name("FILE");
  cmd->add_flag("--copy-images", o->site.copy_images,
                "Copy full images into the site (OUT/images), so that it can be moved without "
                "the work dir");
  cmd->add_option("--thumb-px", o->site.thumb_px, "Longest side of a thumbnail")
      ->capture_default_str();
  cmd->add_option("-j,--jobs", o->site.workers, "Threads (0: one per core)")->capture_default_str();
  cmd->add_option("--title", o->site.title, "Heading of the index page")->capture_default_str();
  cmd->callback([&g, o] { run_view(g, *o); });
}

}  // namespace rar::cli
