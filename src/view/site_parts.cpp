// The helpers every page of the viewer uses: files, links, images, edges, page names.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <set>
#include <system_error>

#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "view/site_context.hpp"

namespace rar::view::detail {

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

// The sim episode of an item in a results dir (`rar-eval sim --out` into it or its sim/).
fs::path find_episode(const fs::path& results_dir, const std::string& item) {
  std::error_code ec;
  for (const fs::path& d : {results_dir, results_dir / "sim"}) {
    const fs::path p = d / (sim::episode_stem(item) + ".episode.json");
    if (fs::is_regular_file(p, ec)) return p;
  }
  return {};
}

}  // namespace rar::view::detail
