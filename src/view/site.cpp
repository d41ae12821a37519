// The viewer's site: page models built from results files, the report of each run and the
// work-dir index, rendered through templates/view/. Models hold raw values only; the
// template engine escapes each exactly once.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <mutex>
#include <numbers>
#include <set>
#include <sstream>
#include <system_error>
#include <unordered_map>

#include "rar/dir_lock.hpp"
#include "rar/image.hpp"
#include "rar/log.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/runner.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"
#include "view/site_context.hpp"

namespace rar::view {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace detail;

// The site's own files, so that a new build removes the pages of an old one that it does not
// write again (an item no longer in the results) and nothing else: OUT/.rar-view-files
// lists every file the last build wrote, relative to OUT; files that are not in it (a
// user's, the .lock) are never deleted.
class SiteFiles {
 public:
  explicit SiteFiles(fs::path out) : out_(std::move(out)) {}
  void add(const fs::path& file) {
    std::lock_guard lock(mu_);
    files_.insert(file.lexically_relative(out_).generic_string());
  }
  // Deletes what the previous build listed and this one did not write, then lists this one's.
  void finish() {
    const fs::path manifest = out_ / kManifest;
    std::error_code ec;
    if (fs::is_regular_file(manifest, ec)) {
      std::istringstream in(read_file(manifest));
      int removed = 0;
      for (std::string line; std::getline(in, line);) {
        const fs::path rel = fs::path(line).lexically_normal();
        // Only plain relative paths inside the site (a damaged list deletes nothing else).
        if (line.empty() || rel.is_absolute() || rel.empty() || *rel.begin() == ".." ||
            files_.count(rel.generic_string()) || rel == kManifest)
          continue;
        const fs::path file = out_ / rel;
        if (!fs::is_regular_file(fs::symlink_status(file, ec))) continue;
        if (fs::remove(file, ec)) ++removed;
        // Directories it leaves empty go too (runs/OLD/items/), up to the site itself.
        for (fs::path d = file.parent_path(); d != out_ && d.string().size() > out_.string().size();
             d = d.parent_path())
          if (!fs::is_empty(d, ec) || ec || !fs::remove(d, ec)) break;
      }
      if (removed > 0)
        rar::log::info("{}: removed {} files of the previous site that this one does not have",
                       out_.string(), removed);
    }
    std::string text;
    for (const std::string& f : files_) text += f + "\n";
    write_file_atomic(manifest, text);
  }

  static constexpr const char* kManifest = ".rar-view-files";

 private:
  fs::path out_;
  std::mutex mu_;
  std::set<std::string> files_;
};

// A run's wall time for the index: the run_end records' when every invocation recorded
// one; otherwise what there is, labelled; for a file without any, the sum of the requests'
// elapsed_s (which overlap under --concurrency and leave out building and writing).
std::string run_wall(const ResultsFile& results, double requests_elapsed) {
  const std::size_t timed = results.timed_runs(), runs = results.runs.size();
  if (timed > 0) {
    std::string s = duration(results.wall_s());
    if (timed < runs)
      return s + fmt::format(" ({} of {} run segments recorded their wall time)", timed, runs);
    return timed > 1 ? s + fmt::format(" (sum of {} run segments)", timed) : s;
  }
  return requests_elapsed > 0
             ? duration(requests_elapsed) + " (sum over requests; no run wall time recorded)"
             : std::string("-");
}

std::string served_models(const ResultsFile& r) {
  std::set<std::string> served;
  bool offline = false;
  for (const auto& [_, l] : r.lines) {
    if (l.answer && !l.answer->served_model.empty()) served.insert(l.answer->served_model);
    offline |= l.offline;
  }
  std::string s;
  for (const auto& m : served) s += (s.empty() ? "" : ", ") + m;
  if (s.empty()) return offline ? "offline predictors" : "unknown";
  return s;
}

}  // namespace

std::string slug(const std::string& id) {
  std::string s;
  bool replaced = id.empty();
  for (unsigned char ch : id) {
    if (std::isalnum(ch) || ch == '.' || ch == '_' || ch == '-') {
      s += static_cast<char>(ch);
    } else {
      s += '_';
      replaced = true;
    }
  }
  if (s.size() > 80) {
    s.resize(80);
    replaced = true;
  }
  if (!s.empty() && s.front() == '.') {
    s.front() = '_';
    replaced = true;
  }
  if (replaced) s += "-" + sha256_hex(id).substr(0, 8);
  return s;
}

json graph_model(const Item& item, const EdgeSet& predicted) {
  const int n = std::max(1, item.parts_ct);
  const double size = 360, cx = 180, cy = 180, radius = n <= 2 ? 90 : 150;
  const double node_r = n > 30 ? 7 : 11;
  std::vector<std::pair<double, double>> pos(n);
  for (int i = 0; i < n; ++i) {
    const double a = -std::numbers::pi / 2 + 2 * std::numbers::pi * i / n;
    pos[i] = {cx + radius * std::cos(a), cy + radius * std::sin(a)};
  }
  auto coord = [](double v) { return fmt::format("{:.1f}", v); };
  EdgeSet pred = predicted;
  std::sort(pred.begin(), pred.end());
  pred.erase(std::unique(pred.begin(), pred.end()), pred.end());
  const EdgeSet& truth = item.connections;
  struct Kind {
    const char* name;
    const char* colour;
    const char* dash;
    const char* label;
    EdgeSet edges;
  };
  std::vector<Kind> kinds{
      {"tp", "#1b7f3b", "none", "predicted and true (TP)", intersect(pred, truth)},
      {"fp", "#c62828", "7 4", "predicted, not true (FP)", minus(pred, truth)},
      {"fn", "#1f5fbf", "2 4", "true, not predicted (FN)", minus(truth, pred)}};
  json edges = json::array(), legend = json::array();
  int row = 0;
  for (const Kind& k : kinds) {
    for (const Edge& e : k.edges) {
      if (e.first < 0 || e.second < 0 || e.first >= n || e.second >= n) continue;
      edges.push_back({{"kind", k.name},
                       {"a", e.first},
                       {"b", e.second},
                       {"x1", coord(pos[e.first].first)},
                       {"y1", coord(pos[e.first].second)},
                       {"x2", coord(pos[e.second].first)},
                       {"y2", coord(pos[e.second].second)},
                       {"colour", k.colour},
                       {"dash", k.dash},
                       {"width", std::string(k.name) == "tp" ? "3" : "2.5"},
                       {"label", k.label}});
    }
    const double y = size + 16 + 20 * row++;
    legend.push_back({{"kind", k.name},
                      {"x1", "12"},
                      {"x2", "52"},
                      {"y", coord(y)},
                      {"tx", "60"},
                      {"ty", coord(y + 4)},
                      {"colour", k.colour},
                      {"dash", k.dash},
                      {"label", k.label},
                      {"count", k.edges.size()}});
  }
  json nodes = json::array();
  for (int i = 0; i < n; ++i)
    nodes.push_back({{"x", coord(pos[i].first)},
                     {"y", coord(pos[i].second)},
                     {"ty", coord(pos[i].second + node_r * 0.4)},
                     {"r", coord(node_r)},
                     {"font", node_r > 8 ? "11" : "8"},
                     {"label", std::to_string(i)}});
  return {{"item", item.id()},
          {"size", coord(size)},
          {"height", coord(size + 16 + 20 * 3)},
          {"edges", edges},
          {"nodes", nodes},
          {"legend", legend},
          {"tp", kinds[0].edges.size()},
          {"fp", kinds[1].edges.size()},
          {"fn", kinds[2].edges.size()}};
}

SiteStats write_site(const std::vector<fs::path>& results, const Dataset& dataset,
                     const fs::path& out_given, const SiteOptions& options) {
  const Templates templates = Templates::load(
      options.templates_dir.empty() ? default_templates_dir() : options.templates_dir);
  const fs::path out = fs::absolute(out_given).lexically_normal();
  const DirLock lock(out, "writing this site");  // one writer of a site at a time
  SiteContext c{dataset, options, templates, out, read_work_index(options.work_dir),
                {},      {},      {},        {}};
  for (const fs::path& root : {options.work_dir, dataset.root()}) {
    std::error_code root_ec;
    const fs::path real = fs::weakly_canonical(fs::absolute(root), root_ec);
    if (!root_ec && !real.empty()) c.image_roots.push_back(real);
  }
  SiteFiles files(out);
  auto put_page = [&files](const fs::path& p, const std::string& html) {
    write_page(p, html);
    files.add(p);
  };
  for (const auto& [id, e] : c.index) {
    if (!e.overview.empty()) c.origin_by_tail[tail(e.overview)] = {id, -1};
    for (std::size_t i = 0; i < e.pages.size(); ++i)
      c.origin_by_tail[tail(e.pages[i])] = {id, static_cast<int>(i)};
  }

  const auto t_start = std::chrono::steady_clock::now();
  auto since = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  };
  // Read and report every run.
  std::vector<RunInput> inputs(results.size());
  std::set<std::string> ids;
  for (std::size_t i = 0; i < results.size(); ++i) {
    RunInput& r = inputs[i];
    r.dir = results[i];
    r.results = read_results(r.dir);
    if (r.results.lines.empty()) throw DataError(empty_results_message(r.dir));
    // The directory's real name, as the report names it: "runA/", "." and "x/.." name a
    // directory too (their lexical file name is empty or a dot).
    fs::path named = fs::weakly_canonical(fs::absolute(r.dir));
    if (named.filename() == "results.jsonl" || named.extension() == ".jsonl")
      named = named.filename() == "results.jsonl" ? named.parent_path() : named.replace_extension();
    if (named.filename().empty()) named = "root";  // the file system's root itself
    r.source = named.filename().string();
    r.file = fs::is_directory(r.dir) ? fs::absolute(r.dir / "results.jsonl").lexically_normal()
                                     : fs::absolute(r.dir).lexically_normal();
    std::string id = slug(named.filename().string());
    for (int k = 2; ids.count(id); ++k)
      id = slug(named.filename().string()) + "-" + std::to_string(k);
    ids.insert(id);
    r.id = id;
    if (!r.results.runs.empty()) r.started = r.results.runs.front().started_at;
    r.runs = read_runs(r.dir, dataset);
    std::vector<const Item*> items;
    std::set<std::string> tree_items;  // the tree task's lines (not among the report's runs)
    for (const auto& [_, line] : r.results.lines)
      if (line.is_tree()) tree_items.insert(line.item);
    for (const Item& it : dataset.items())
      if (tree_items.count(it.id()) ||
          std::any_of(r.runs.begin(), r.runs.end(),
                      [&](const Run& run) { return run.predictions.count(it.id()) > 0; }))
        items.push_back(&it);
    if (items.empty()) throw DataError(r.dir.string() + ": no line names an item of the dataset");
    std::set<std::string> taken;
    for (const Run& run : r.runs) taken.insert(run.config);
    for (const std::string& f : options.floors) {
      if (taken.count(f)) continue;
      PredictorOptions po;
      po.cache_dir = options.work_dir;
      r.runs.push_back(predictor_run(f, dataset, items, po));
      ++r.floors;
    }
    ReportOptions ro;
    ro.bootstrap.resamples = options.resamples;
    ro.bootstrap.seed = options.seed;
    ro.paper = options.paper;
    ro.title = r.id;
    r.report = build_report(r.runs, r.floors, items, ro);
    add_report_tree_tables(r.report, {r.dir}, items);  // the run page's tree tables
  }

  rar::log::debug("view: {} runs read and reported at {:.2f} s", inputs.size(), since());
  // Thumbnails of every image any page shows, made (or found) in parallel.
  std::set<fs::path> sources;
  for (const RunInput& r : inputs)
    for (const auto& [_, line] : r.results.lines) {
      std::vector<fs::path> imgs = prompt_images(line);
      for (const fs::path& p : imgs) {
        const fs::path resolved = resolve_image(c, p);
        if (from_this_run(c, resolved))
          sources.insert(resolved);
        else if (c.foreign.insert(resolved).second)
          rar::log::warn(
              "{}: {} {}: the prompt names the image {}, which is outside the work dir and the "
              "dataset; not read, shown as not from this run",
              r.source, line.config, line.item, p.string());
      }
      if (imgs.empty())
        if (auto e = c.index.find(line.item); e != c.index.end() && !e->second.overview.empty())
          sources.insert(e->second.overview);
      const fs::path ep =
          find_episode(fs::is_directory(r.dir) ? r.dir : r.dir.parent_path(), line.item);
      if (!ep.empty()) {
        std::string stem = ep.filename().string();
        stem.resize(stem.size() - std::string(".episode.json").size());
        sources.insert(fs::absolute(ep.parent_path() / (stem + ".contact.png")).lexically_normal());
      }
    }
  SiteStats stats;
  std::vector<Thumbnail> thumbs;
  std::error_code ec;
  for (const fs::path& s : sources) {
    if (!fs::is_regular_file(s, ec)) {
      ++stats.missing_images;
      continue;
    }
    thumbs.push_back({s, "", "", "", false});
  }
  make_thumbnails(thumbs, options.work_dir, options.thumb_px, options.thumb_quality,
                  options.workers);
  fs::create_directories(out / "thumbs");
  for (Thumbnail& t : thumbs) {
    if (t.thumb.empty()) {
      rar::log::warn("{}: no thumbnail: {}", t.source.string(), t.error);
      ++stats.missing_images;
      continue;
    }
    ++stats.thumbnails;
    stats.thumbnails_made += t.made;
    const fs::path dest = out / "thumbs" / (t.key + ".jpg");
    if (!fs::exists(dest, ec)) fs::copy_file(t.thumb, dest, fs::copy_options::overwrite_existing);
    files.add(dest);
    if (options.copy_images) {
      const fs::path full = out / "images" / (t.key + t.source.extension().string());
      fs::create_directories(full.parent_path());
      if (!fs::exists(full, ec))
        fs::copy_file(t.source, full, fs::copy_options::overwrite_existing);
      files.add(full);
    }
    c.thumbs.emplace(t.source, t);
  }

  rar::log::debug("view: {} thumbnails ready at {:.2f} s", thumbs.size(), since());
  // The pages of each run.
  json index_runs = json::array();
  for (const RunInput& r : inputs) {
    const fs::path run_dir = out / "runs" / r.id;
    fs::create_directories(run_dir / "items");
    std::vector<std::pair<std::string, std::string>> plots;
    // Plots need the cairo plugin; a site without them is still a site.
    if (options.plots) {
      try {
        plots = write_plots(r.report, run_dir / "plots");
        for (const auto& [file, caption] : plots) files.add(run_dir / "plots" / file);
      } catch (const std::exception& e) {
        rar::log::warn("{}: no plots on the run page: {}", r.id, e.what());
      }
    }

    // Comparison pages: one per pair of the paired tests (either order).
    std::map<std::string, const Run*> by_label;
    for (const Run& run : r.runs) by_label[run.config] = &run;
    std::map<std::pair<std::string, std::string>, std::string> compare;
    for (const PairedTest& t : r.report.paired) {
      if (!t.tested() || compare.count({t.a, t.b})) continue;
      auto a = by_label.find(t.a), b = by_label.find(t.b);
      if (a == by_label.end() || b == by_label.end()) continue;
      const std::string name = compare_page_name(t.a, t.b);
      put_page(run_dir / "compare" / name,
               compare_page(c, r, {t.a, a->second, &r.results, "../items/"},
                            {t.b, b->second, &r.results, "../items/"}));
      compare[{t.a, t.b}] = name;
      ++stats.compare_pages;
    }
    // The same config in another run given: a paired test on the items both have (F1) and
    // a comparison page, in the paired-tests table below the run's own.
    json cross = json::array();
    for (const RunInput& other : inputs) {
      if (&other == &r) continue;
      std::map<std::string, const Run*> other_by_label;
      for (const Run& run : other.runs) other_by_label[run.config] = &run;
      for (const std::string& config : r.results.configs) {
        auto a = by_label.find(config);
        auto b = other_by_label.find(config);
        if (a == by_label.end() || b == other_by_label.end()) continue;
        std::vector<double> fa, fb;
        for (const auto& [id, pa] : a->second->predictions) {
          auto pb = b->second->predictions.find(id);
          const Item* item = dataset.find(id);
          if (pb == b->second->predictions.end() || !item) continue;
          fa.push_back(score_item(*item, pa.edges).f1);
          fb.push_back(score_item(*item, pb->second.edges).f1);
        }
        if (fa.empty()) continue;
        BootstrapOptions bo;
        bo.resamples = options.resamples;
        bo.seed = options.seed;
        const PairedTest t = paired_test(fa, fb, bo);
        const std::string la = config + " [" + r.id + "]", lb = config + " [" + other.id + "]";
        const std::string name = slug(config) + "--vs-run--" + other.id + ".html";
        put_page(run_dir / "compare" / name,
                 compare_page(c, r, {la, a->second, &r.results, "../items/"},
                              {lb, b->second, &other.results, "../../" + other.id + "/items/"}));
        ++stats.compare_pages;
        cross.push_back({{"a", la},
                         {"b", lb},
                         {"metric", metric_label(Metric::kF1)},
                         {"items", t.items},
                         {"mean_a", num(t.mean_a)},
                         {"mean_b", num(t.mean_b)},
                         {"difference", fmt::format("{:+.3f}", t.difference.estimate)},
                         {"low", fmt::format("{:+.3f}", t.difference.low)},
                         {"high", fmt::format("{:+.3f}", t.difference.high)},
                         {"p", fmt::format("{:.4f}", t.p_value)},
                         {"href", "compare/" + name}});
      }
    }
    const std::string served = served_models(r.results);
    put_page(run_dir / "index.html", run_page(c, r, run_dir, plots, compare, cross, served));

    std::vector<const ResultLine*> lines;
    int unknown = 0;
    for (const auto& [_, line] : r.results.lines)
      if (dataset.find(line.item))
        lines.push_back(&line);
      else
        ++unknown;
    if (unknown > 0)
      rar::log::warn("{}: {} lines name items that are not in the dataset; no page for them",
                     r.source, unknown);
    parallel_for(lines.size(), options.workers, [&](std::size_t i) {
      const ResultLine& line = *lines[i];
      const fs::path page = run_dir / "items" / item_page_name(line.config, line.item);
      put_page(page, item_page(c, r, line, *dataset.find(line.item), page.parent_path()));
    });
    stats.item_pages += static_cast<int>(lines.size());
    rar::log::debug("view: {}: {} item pages written at {:.2f} s", r.id, lines.size(), since());

    // The index row.
    json configs_json = json::array();
    long prompt_tokens = 0, completion_tokens = 0;
    double cost = 0, elapsed = 0;
    bool priced = false;
    for (const auto& [_, l] : r.results.lines) {
      if (!l.answer) continue;
      prompt_tokens += l.answer->usage.prompt_tokens;
      completion_tokens += l.answer->usage.completion_tokens;
      if (l.answer->cost_usd) {
        cost += *l.answer->cost_usd;
        priced = true;
      }
      elapsed += l.answer->elapsed_s;
    }
    for (const MethodReport& mr : r.report.methods) {
      if (mr.floor) continue;
      std::map<std::string, int> counts;
      for (const auto& [key, l] : r.results.lines)
        if (key.first == mr.board.method) ++counts[to_string(l.status)];
      std::string st;
      for (const auto& [s, n] : counts) st += fmt::format("{}{} {}", st.empty() ? "" : ", ", s, n);
      const Interval f1 = mr.overall.at(Metric::kF1), mcc = mr.overall.at(Metric::kMcc);
      configs_json.push_back({{"config", mr.board.method},
                              {"items", mr.board.items.size()},
                              {"statuses", st},
                              {"f1", num(f1.estimate)},
                              {"f1_low", num(f1.low)},
                              {"f1_high", num(f1.high)},
                              {"mcc", num(mcc.estimate)},
                              {"mcc_low", num(mcc.low)},
                              {"mcc_high", num(mcc.high)}});
    }
    if (configs_json.empty())  // floors only: the run's row still shows
      configs_json.push_back({{"config", "-"},
                              {"items", "-"},
                              {"statuses", "-"},
                              {"f1", "-"},
                              {"f1_low", "-"},
                              {"f1_high", "-"},
                              {"mcc", "-"},
                              {"mcc_low", "-"},
                              {"mcc_high", "-"}});
    // One table row per config; the run's own cells span them (index.mustache).
    for (std::size_t i = 0; i < configs_json.size(); ++i) {
      configs_json[i]["first"] = i == 0;
      configs_json[i]["rows"] = configs_json.size();
    }
    index_runs.push_back({{"id", r.id},
                          {"href", "runs/" + r.id + "/index.html"},
                          {"source", r.source},
                          {"results_href", link(out, r.file)},
                          {"served_model", served},
                          {"date", r.started.empty() ? "unknown" : r.started},
                          {"configs", configs_json},
                          {"prompt_tokens", prompt_tokens},
                          {"completion_tokens", completion_tokens},
                          {"cost", priced ? fmt::format("${:.2f}", cost) : std::string("-")},
                          {"wall", run_wall(r.results, elapsed)}});
    ++stats.runs;
  }
  // Newest first (ISO-8601 UTC times sort as text); ties keep the order given.
  std::vector<json> sorted(index_runs.begin(), index_runs.end());
  std::stable_sort(sorted.begin(), sorted.end(), [](const json& a, const json& b) {
    return a["date"].get<std::string>() > b["date"].get<std::string>();
  });
  json index{{"title", options.title},
             {"crumbs", json::array()},
             {"run_count", sorted.size()},
             {"resamples", options.resamples},
             {"runs", sorted}};
  put_page(out / "index.html", templates.render("index", index));
  files.finish();
  return stats;
}

}  // namespace rar::view
