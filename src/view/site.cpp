// The viewer's site: page models built from results files, the report of each run and the
// work-dir index, rendered through templates/view/. Models hold raw values only; the
// template engine escapes each exactly once.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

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
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"

namespace rar::view {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// Pages are generated files, rewritten whole on every run: a plain write, no fsync.
void write_page(const fs::path& p, const std::string& html) {
  fs::create_directories(p.parent_path());
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << html;
  if (!out) throw std::runtime_error(p.string() + ": cannot write");
}

// A relative link from a page in `from_dir` to `target` (both absolute), '/'-separated.
std::string link(const fs::path& from_dir, const fs::path& target) {
  return target.lexically_relative(from_dir).generic_string();
}

json crumb(const std::string& href, const std::string& label) {
  return {{"href", href}, {"label", label}};
}

std::string num(double x) { return fmt3(x); }

std::string duration(double s) {
  if (s < 60) return fmt::format("{:.1f} s", s);
  if (s < 3600) return fmt::format("{:.1f} min", s / 60);
  return fmt::format("{:.2f} h", s / 3600);
}

// The last two components of a path: the work dir's files are content-addressed by their
// directory or file name, so this finds a file recorded under another work-dir location.
std::string tail(const fs::path& p) {
  return (p.parent_path().filename() / p.filename()).generic_string();
}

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

// Whether `p` is a file under one of the image roots, by canonical paths (so neither
// "work/../../x" nor a symlink in the work dir that points elsewhere passes).
bool from_this_run(const SiteContext& c, const fs::path& p) {
  std::error_code ec;
  const fs::path real = fs::weakly_canonical(p, ec);
  if (ec) return false;
  for (const fs::path& root : c.image_roots) {
    const fs::path rel = real.lexically_relative(root);
    if (!rel.empty() && *rel.begin() != ".." && rel != ".") return true;
  }
  return false;
}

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
        spdlog::info("{}: removed {} files of the previous site that this one does not have",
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

// An image as a page shows it: the thumbnail in OUT/thumbs, and the full image (a copy in
// OUT/images with --copy-images, else the file itself) one click away. Null when the file
// could not be read.
json image_model(const SiteContext& c, const fs::path& page_dir, const fs::path& source) {
  auto it = c.thumbs.find(source);
  if (it == c.thumbs.end() || it->second.thumb.empty()) return nullptr;
  const Thumbnail& t = it->second;
  fs::path full = source;
  if (c.options.copy_images) full = c.out / "images" / (t.key + source.extension().string());
  return {{"thumb", link(page_dir, c.out / "thumbs" / (t.key + ".jpg"))},
          {"full", link(page_dir, full)}};
}

// The images a line's prompt holds, in order, as recorded by the runner ("prompt").
std::vector<fs::path> prompt_images(const ResultLine& line) {
  std::vector<fs::path> out;
  if (!line.request) return out;
  for (const PromptMessage& m : line.request->prompt)
    for (const PromptPart& part : m.parts)
      if (part.is_image()) out.push_back(part.image);
  return out;
}

// A recorded image path, or the same content-addressed file under the work dir's index
// when the recorded one is gone (the work dir was moved).
fs::path resolve_image(const SiteContext& c, const fs::path& recorded) {
  std::error_code ec;
  if (fs::is_regular_file(recorded, ec)) return fs::absolute(recorded).lexically_normal();
  auto it = c.origin_by_tail.find(tail(recorded));
  if (it != c.origin_by_tail.end()) {
    auto e = c.index.find(it->second.item);
    if (e != c.index.end()) {
      if (it->second.page < 0) return e->second.overview;
      if (it->second.page < static_cast<int>(e->second.pages.size()))
        return e->second.pages[it->second.page];
    }
  }
  return fs::absolute(recorded).lexically_normal();
}

std::string image_caption(const SiteContext& c, const fs::path& p) {
  auto it = c.origin_by_tail.find(tail(p));
  if (it == c.origin_by_tail.end()) return p.filename().string();
  if (it->second.page < 0) return it->second.item + ", parts overview";
  return fmt::format("{}, page {}", it->second.item, it->second.page);
}

// The item a recorded image came from, or "" when the work index does not know the file.
std::string image_item(const SiteContext& c, const fs::path& p) {
  auto it = c.origin_by_tail.find(tail(p));
  return it == c.origin_by_tail.end() ? std::string() : it->second.item;
}

// What the retriever said of an item, as a thumbnail shows it: "BM25 12.3",
// "CLIP distance 0.41", "thumbnail distance 0.41".
std::string hit_label(const RecordedHit& h) {
  if (h.distance) {
    const std::string who = h.retriever == "clip" ? "CLIP" : h.retriever;
    return fmt::format("{} distance {:.2f}", who.empty() ? "retriever" : who, *h.distance);
  }
  const std::string who = h.retriever == "bm25" ? "BM25" : h.retriever;
  if (!h.score) return (who.empty() ? std::string("retriever") : who) + ": no score";
  return fmt::format("{} {:.1f}", who.empty() ? "score" : who, *h.score);
}

std::string sim_stem(const std::string& item) {
  std::string s = item;
  std::replace(s.begin(), s.end(), '/', '_');
  return s;
}

// The sim episode of an item in a results dir (`rar-eval sim --out` into it or its sim/).
fs::path find_episode(const fs::path& results_dir, const std::string& item) {
  std::error_code ec;
  for (const fs::path& d : {results_dir, results_dir / "sim"}) {
    const fs::path p = d / (sim_stem(item) + ".episode.json");
    if (fs::is_regular_file(p, ec)) return p;
  }
  return {};
}

json sim_model(const SiteContext& c, const fs::path& page_dir, const fs::path& episode) {
  json ep = json::parse(read_file(episode), nullptr, false);
  if (ep.is_discarded() || !ep.is_object()) return nullptr;
  auto str = [](const json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); };
  json steps = json::array();
  if (ep.contains("steps") && ep["steps"].is_array())
    for (const auto& s : ep["steps"]) {
      if (!s.is_object()) continue;
      steps.push_back({{"step", str(s.value("step", json()))},
                       {"part", str(s.value("part", json()))},
                       {"valid", str(s.value("valid", json()))},
                       {"executed", str(s.value("executed", json()))},
                       {"fixed_to", str(s.value("fixed_to", json::array()))},
                       {"chooser", str(s.value("chooser", json()))}});
    }
  fs::path contact =
      episode.parent_path() /
      (episode.filename().string().substr(
           0, episode.filename().string().size() - std::string(".episode.json").size()) +
       ".contact.png");
  json contact_model = image_model(c, page_dir, fs::absolute(contact).lexically_normal());
  return {{"file", link(page_dir, fs::absolute(episode).lexically_normal())},
          {"outcome", str(ep.value("outcome", json()))},
          {"valid_placed", str(ep.value("valid_placed", json()))},
          {"parts", str(ep.value("parts", json()))},
          {"stop_reason", str(ep.value("stop_reason", json()))},
          {"contact", contact_model.is_null() ? json(false) : contact_model},
          {"steps", steps}};
}

std::string edges_text(const EdgeSet& edges) {
  if (edges.empty()) return "none";
  std::string s;
  for (const Edge& e : edges) s += fmt::format("{}{}-{}", s.empty() ? "" : ", ", e.first, e.second);
  return s;
}

EdgeSet intersect(const EdgeSet& a, const EdgeSet& b) {
  EdgeSet out;
  std::set_intersection(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(out));
  return out;
}
EdgeSet minus(const EdgeSet& a, const EdgeSet& b) {
  EdgeSet out;
  std::set_difference(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(out));
  return out;
}

std::string item_page_name(const std::string& config, const std::string& item) {
  return slug(config) + "--" + slug(item) + ".html";
}

std::string compare_page_name(const std::string& a, const std::string& b) {
  return slug(a) + "--vs--" + slug(b) + ".html";
}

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

// The item page of one (config, item) line.
std::string item_page(const SiteContext& c, const RunInput& run, const ResultLine& line,
                      const Item& item, const fs::path& page_dir) {
  const std::optional<AnswerRecord>& answer = line.answer;
  const std::optional<RequestRecord>& request = line.request;
  const bool has_hits = request && request->has_retrieval_hits;
  // What every command scores the line as (rar::scored_prediction): cleaned, dropped counted.
  const Prediction scored = scored_prediction(line, item);
  const EdgeSet& predicted = scored.edges;
  const ItemScore score = score_item(item, predicted);

  json m;
  m["title"] = line.item + " · " + line.config;
  m["crumbs"] = json::array({crumb("../../../index.html", "runs"), crumb("../index.html", run.id)});
  m["item"] = line.item;
  m["config"] = line.config;
  m["category"] = item.category;
  m["parts"] = item.parts_ct;
  m["status"] = to_string(line.status);
  m["reason"] = line.reason;
  m["has_reason"] = !line.reason.empty();

  // The overview the model saw: the prompt's first image, else the work index's.
  const std::vector<fs::path> images = prompt_images(line);
  fs::path overview;
  bool in_prompt = false;
  std::size_t first_retrieved = 0;
  if (!images.empty()) {
    overview = resolve_image(c, images.front());
    in_prompt = true;
    first_retrieved = 1;
  } else if (auto e = c.index.find(line.item); e != c.index.end()) {
    overview = e->second.overview;
  }
  const bool overview_foreign = in_prompt && c.foreign.count(overview) > 0;
  json ov = overview.empty() || overview_foreign ? json() : image_model(c, page_dir, overview);
  json missing = json::array(), foreign = json::array();
  m["overview_foreign"] = overview_foreign ? json(images.front().string()) : json(false);
  if (overview_foreign) {
    m["overview"] = false;
    m["overview_missing"] = "";
    foreign.push_back(images.front().string());
  } else if (!ov.is_null()) {
    ov["in_prompt"] = in_prompt;
    m["overview"] = ov;
    m["overview_missing"] = "";
  } else {
    m["overview"] = false;
    m["overview_missing"] =
        overview.empty()
            ? "No overview: the line records no prompt and the work dir's index.json has none "
              "for this item (rar-eval prepare writes it)."
            : "The overview " + overview.filename().string() + " could not be read.";
    if (!overview.empty()) missing.push_back(overview.filename().string());
  }

  json retrieved = json::array();
  for (std::size_t i = first_retrieved; i < images.size(); ++i) {
    const fs::path p = resolve_image(c, images[i]);
    if (c.foreign.count(p)) {
      foreign.push_back(images[i].string());
      continue;
    }
    json im = image_model(c, page_dir, p);
    if (im.is_null()) {
      missing.push_back(p.filename().string());
      continue;
    }
    im["caption"] = fmt::format("image {}: {}", i + 1, image_caption(c, p));
    // Its retrieval score: the hit of the item the image came from.
    std::string score = "score not recorded";
    if (has_hits) {
      const std::string from = image_item(c, p);
      const std::vector<RecordedHit>& hits = request->retrieval_hits;
      auto hit = std::find_if(hits.begin(), hits.end(),
                              [&](const RecordedHit& h) { return h.item == from; });
      score = hit != hits.end() ? hit_label(*hit)
              : from.empty()    ? "source item unknown; no score"
                                : "no score for " + from;
    }
    im["score"] = score;
    retrieved.push_back(std::move(im));
  }
  json retrieved_items = json::array();
  if (has_hits)
    for (const RecordedHit& h : request->retrieval_hits)
      retrieved_items.push_back(h.item + " (" + hit_label(h) + ")");
  else if (request)
    for (const std::string& r : request->retrieved) retrieved_items.push_back(r);
  m["retrieved"] = retrieved;
  m["retrieved_items"] = retrieved_items;
  m["retrieved_items_any"] = !retrieved_items.empty();
  m["missing_images"] = missing;
  m["missing_images_any"] = !missing.empty();
  m["foreign_images"] = foreign;
  m["foreign_images_any"] = !foreign.empty();
  m["retrieved_note"] =
      line.offline ? "An offline predictor: nothing was retrieved or sent."
      : images.empty()
          ? "This line records no prompt (written before the runner recorded one, or the request "
            "was never built)."
          : fmt::format(
                "{} retrieved image(s) after the overview, with the item and page each came "
                "from and its retriever's score (BM25: higher is closer; CLIP or thumbnail "
                "FAISS: squared L2 distance between unit vectors, lower is closer).{}",
                images.size() - first_retrieved,
                has_hits ? ""
                         : " This line was written before the runner recorded "
                           "retrieval scores: score not recorded.");

  // The prompt, text as sent and each image where it was.
  json messages = json::array();
  int n_image = 0;
  if (request)
    for (const PromptMessage& msg : request->prompt) {
      json parts = json::array();
      for (const PromptPart& part : msg.parts) {
        if (part.is_image()) {
          ++n_image;
          parts.push_back({{"is_text", false},
                           {"is_image", true},
                           {"text", ""},
                           {"n", n_image},
                           {"label", image_caption(c, part.image)}});
        } else {
          parts.push_back({{"is_text", true},
                           {"is_image", false},
                           {"text", part.text},
                           {"n", 0},
                           {"label", ""}});
        }
      }
      messages.push_back({{"role", msg.role.empty() ? "?" : msg.role}, {"parts", parts}});
    }
  m["messages"] = messages;
  m["prompt_note"] = messages.empty() ? "No prompt recorded for this line."
                                      : "Messages in order; [image N: ...] marks where each "
                                        "image was sent.";

  m["raw_answer"] =
      answer && answer->raw_text
          ? *answer->raw_text
          : std::string(line.offline ? "(offline predictor: no answer)" : "(no answer recorded)");
  m["parse"] = answer && !answer->parse_strategy.empty() ? answer->parse_strategy
               : line.offline                            ? "offline"
                                                         : "-";
  // What validation dropped: from the model's answer when it was parsed, and what the
  // scoring rule dropped from the recorded entries (a line edited by hand).
  const DroppedEntries d = answer && answer->dropped ? *answer->dropped : DroppedEntries{};
  const int out_of_range = d.out_of_range + scored.out_of_range;
  const int self_loops = d.self_loops + scored.self_loops;
  const int duplicates = d.duplicates + scored.duplicates;
  if ((answer && answer->dropped) || out_of_range + self_loops + duplicates > 0)
    m["dropped"] = fmt::format(
        "Dropped by validation: {} out of range, {} self-loops, {} duplicates, {} malformed "
        "entries.",
        out_of_range, self_loops, duplicates, d.malformed);
  else
    m["dropped"] = "";

  // The graph, on one layout of the parts.
  m["graph"] = c.templates.render("graph", graph_model(item, predicted));

  json facts = json::array();
  auto fact = [&](const std::string& label, const std::string& value) {
    facts.push_back({{"label", label}, {"value", value}});
  };
  for (const Metric& metric : all_metrics())
    fact(metric_label(metric), format_metric(metric.spec(), metric_value(score, metric)));
  fact("TP / FP / FN", fmt::format("{} / {} / {}", score.tp, score.fp, score.fn));
  fact("Predicted / true connections",
       fmt::format("{} / {}", predicted.size(), item.connections.size()));
  if (answer) {
    const AnswerRecord& a = *answer;
    fact("Tokens (prompt / cached / completion)",
         fmt::format("{} / {} / {}", a.usage.prompt_tokens, a.usage.cached_prompt_tokens,
                     a.usage.completion_tokens));
    fact("Latency", fmt::format("{:.2f} s", a.latency_s));
    fact("Elapsed (with retries)", fmt::format("{:.2f} s", a.elapsed_s));
    fact("Attempts", std::to_string(a.attempts));
    fact("Cost", a.cost_usd ? fmt::format("${:.4f}", *a.cost_usd)
                            : std::string("unknown (no price for the model)"));
    fact("Cache hit", a.cached ? "yes" : "no");
    if (!a.served_model.empty()) fact("Served model", a.served_model);
    if (!a.finish_reason.empty()) fact("Finish reason", a.finish_reason);
    if (!a.request_hash.empty()) fact("Request hash", a.request_hash);
  }
  m["facts"] = facts;

  const fs::path episode =
      find_episode(fs::is_directory(run.dir) ? run.dir : run.dir.parent_path(), line.item);
  json sim = episode.empty() ? json() : sim_model(c, page_dir, episode);
  m["sim"] = sim.is_null() ? json(false) : sim;
  m["sim_note"] = episode.empty() ? "No sim episode for this item in the results dir (rar-eval sim "
                                    "--out into it, or its sim/, writes one)."
                                  : "The episode file could not be read.";
  return c.templates.render("item", m);
}

// One side of a comparison: a run's predictions for a config (or a floor), where its lines
// are and where its item pages are, relative to the comparison page.
struct Side {
  std::string label;
  const Run* run = nullptr;
  const ResultsFile* results = nullptr;
  std::string items_href;  // "../items/" or "../../OTHER/items/"
};

// A comparison page of two configs (of one run, or the same config of two runs) on the
// items both have.
std::string compare_page(const SiteContext& c, const RunInput& run, const Side& a, const Side& b) {
  json rows = json::array();
  std::vector<std::pair<double, json>> sorted;
  for (const auto& [id, pa] : a.run->predictions) {
    auto pb = b.run->predictions.find(id);
    if (pb == b.run->predictions.end()) continue;
    const Item* item = c.dataset.find(id);
    if (!item) continue;
    const ItemScore sa = score_item(*item, pa.edges), sb = score_item(*item, pb->second.edges);
    const EdgeSet tp_a = intersect(pa.edges, item->connections);
    const EdgeSet tp_b = intersect(pb->second.edges, item->connections);
    auto status = [&](const Side& side) {
      const ResultLine* l = side.results->find(side.run->config, id);
      return l ? std::string(to_string(l->status)) : std::string("floor");
    };
    auto href = [&](const Side& side) {
      return side.results->find(side.run->config, id)
                 ? json(side.items_href + item_page_name(side.run->config, id))
                 : json(false);
    };
    json row{{"item", id},
             {"parts", item->parts_ct},
             {"f1_a", num(sa.f1)},
             {"f1_b", num(sb.f1)},
             {"diff", fmt::format("{:+.3f}", sa.f1 - sb.f1)},
             {"only_a", edges_text(minus(tp_a, tp_b))},
             {"only_b", edges_text(minus(tp_b, tp_a))},
             {"status_a", status(a)},
             {"status_b", status(b)},
             {"href_a", href(a)},
             {"href_b", href(b)}};
    sorted.emplace_back(-(sa.f1 - sb.f1), std::move(row));
  }
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const auto& x, const auto& y) { return x.first < y.first; });
  for (auto& [_, row] : sorted) rows.push_back(std::move(row));
  json m{{"title", a.label + " vs " + b.label},
         {"crumbs",
          json::array({crumb("../../../index.html", "runs"), crumb("../index.html", run.id)})},
         {"a", a.label},
         {"b", b.label},
         {"rows", rows}};
  return c.templates.render("compare", m);
}

std::string run_page(const SiteContext& c, const RunInput& run, const fs::path& run_dir,
                     const std::vector<std::pair<std::string, std::string>>& plots,
                     const std::map<std::pair<std::string, std::string>, std::string>& compare,
                     const json& cross_run_pairs, const std::string& served) {
  json m;
  m["title"] = run.id;
  m["crumbs"] = json::array({crumb("../../index.html", "runs")});
  m["source"] = run.source;
  m["results_href"] = link(run_dir, run.file);
  m["served_model"] = served;
  m["date"] = run.started.empty() ? "unknown" : run.started;
  m["resamples"] = c.options.resamples;
  std::string floors;
  for (const auto& f : c.options.floors) floors += (floors.empty() ? "" : ", ") + f;
  m["floors"] = floors.empty() ? "none" : floors;

  json tables = json::array();
  for (const Table& t : run.report.tables) {
    json rows = json::array();
    for (const auto& r : t.rows) rows.push_back({{"cells", r}});
    json tm{{"id", slug(t.id)}, {"title", t.title}, {"columns", t.columns},
            {"rows", rows},     {"note", t.note},   {"has_note", !t.note.empty()}};
    tables.push_back({{"html", c.templates.render("table", tm)}});
  }
  m["tables"] = tables;
  json pl = json::array();
  for (const auto& [file, caption] : plots)
    pl.push_back({{"file", "plots/" + file}, {"caption", caption}});
  m["plots"] = pl;

  json paired = json::array();
  for (const PairedTest& t : run.report.paired) {
    auto it = compare.find({t.a, t.b});
    paired.push_back(
        {{"a", t.a},
         {"b", t.b},
         {"metric", metric_label(t.metric)},
         {"items", t.items},
         {"mean_a", t.tested() ? num(t.mean_a) : "-"},
         {"mean_b", t.tested() ? num(t.mean_b) : "-"},
         {"difference", t.tested() ? fmt::format("{:+.3f}", t.difference.estimate) : "-"},
         {"low", t.tested() ? fmt::format("{:+.3f}", t.difference.low) : "-"},
         {"high", t.tested() ? fmt::format("{:+.3f}", t.difference.high) : "-"},
         {"p", t.tested() ? fmt::format("{:.4f}", t.p_value) : "-"},
         {"href", it == compare.end() ? json(false) : json("compare/" + it->second)}});
  }
  for (const auto& row : cross_run_pairs) paired.push_back(row);
  m["paired"] = paired;

  std::set<std::string> categories, statuses, buckets_seen, parses;
  json items = json::array();
  for (const auto& [key, line] : run.results.lines) {
    const Item* item = c.dataset.find(line.item);
    if (!item) continue;
    const ItemScore s = score_item(*item, scored_prediction(line, *item).edges);
    const std::string parse = line.answer && !line.answer->parse_strategy.empty()
                                  ? line.answer->parse_strategy
                              : line.offline ? "offline"
                                             : "-";
    const std::string status = to_string(line.status);
    const std::string bucket = part_bucket(item->parts_ct);
    categories.insert(item->category);
    statuses.insert(status);
    buckets_seen.insert(bucket);
    parses.insert(parse);
    items.push_back({{"item", line.item},
                     {"config", line.config},
                     {"category", item->category},
                     {"bucket", bucket},
                     {"parts", item->parts_ct},
                     {"status", status},
                     {"parse", parse},
                     {"f1", num(s.f1)},
                     {"mcc", num(s.mcc)},
                     {"href", "items/" + item_page_name(line.config, line.item)}});
  }
  json buckets = json::array();
  for (const auto& b : part_bucket_names())
    if (buckets_seen.count(b)) buckets.push_back(b);
  m["items"] = items;
  m["item_count"] = items.size();
  m["categories"] = categories;
  m["statuses"] = statuses;
  m["buckets"] = buckets;
  m["parses"] = parses;
  return c.templates.render("run", m);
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
    if (!r.results.runs.empty()) r.started = r.results.runs.front().value("started_at", "");
    r.runs = read_runs(r.dir, dataset);
    std::vector<const Item*> items;
    for (const Item& it : dataset.items())
      for (const Run& run : r.runs)
        if (run.predictions.count(it.id())) {
          items.push_back(&it);
          break;
        }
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
  }

  spdlog::debug("view: {} runs read and reported at {:.2f} s", inputs.size(), since());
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
          spdlog::warn(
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
      spdlog::warn("{}: no thumbnail: {}", t.source.string(), t.error);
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

  spdlog::debug("view: {} thumbnails ready at {:.2f} s", thumbs.size(), since());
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
        spdlog::warn("{}: no plots on the run page: {}", r.id, e.what());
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
      spdlog::warn("{}: {} lines name items that are not in the dataset; no page for them",
                   r.source, unknown);
    parallel_for(lines.size(), options.workers, [&](std::size_t i) {
      const ResultLine& line = *lines[i];
      const fs::path page = run_dir / "items" / item_page_name(line.config, line.item);
      put_page(page, item_page(c, r, line, *dataset.find(line.item), page.parent_path()));
    });
    stats.item_pages += static_cast<int>(lines.size());
    spdlog::debug("view: {}: {} item pages written at {:.2f} s", r.id, lines.size(), since());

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
