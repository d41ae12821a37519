// Parts overview, the stage's side: the layout, the content-hash cache, reading the meshes
// (rar::load_mesh) and the batch over items. The drawing (OSMesa, OpenCV) is in the plugin
// librar_render.so (overview_draw.cpp), loaded only when an overview is not in the cache.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "assets/render_plugin.hpp"
#include "rar/assets.hpp"
#include "rar/file_hashes.hpp"
#include "rar/image.hpp"
#include "rar/log.hpp"
#include "rar/mesh.hpp"
#include "rar/util.hpp"

namespace fs = std::filesystem;

namespace rar {

namespace {

// Bumped whenever the picture changes for the same inputs, so old overviews are not reused.
constexpr int kOverviewVersion = 3;

constexpr int kLabelStrip = 46;  // px under each drawing: label + size bar
constexpr int kGap = 10;         // px between tiles and around the grid

std::string overview_key(const Item& item, const OverviewOptions& o, const fs::path& work_dir,
                         std::vector<std::string>* mesh_hashes) {
  std::string key = "overview v" + std::to_string(kOverviewVersion) +
                    " tile=" + std::to_string(o.tile_px) + " ss=" + std::to_string(o.supersample) +
                    " bar=" + std::to_string(o.size_bar) + " n=" + std::to_string(item.parts_ct);
  for (int i = 0; i < item.parts_ct; ++i) {
    std::string h = "missing";
    const fs::path p =
        i < static_cast<int>(item.assets.meshes.size()) ? item.assets.meshes[i] : fs::path();
    if (!p.empty()) {
      try {
        h = FileHashCache::of_work_dir(work_dir).sha256(p);
      } catch (const std::exception&) {
        h = "unreadable";
      }
    }
    key += " " + h;
    mesh_hashes->push_back(h);
  }
  return sha256_hex(key);
}

}  // namespace

const RenderPlugin& render_plugin(std::string_view purpose) {
  return plugin::load<RenderPlugin>(kRenderPluginFile, kRenderPluginEntry, purpose);
}

OverviewLayout overview_layout(int parts_ct, const OverviewOptions& o) {
  OverviewLayout l;
  const int n = std::max(parts_ct, 1);
  l.columns = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n))));
  l.rows = (n + l.columns - 1) / l.columns;
  const int tile_h = o.tile_px + kLabelStrip;
  l.width = kGap + l.columns * (o.tile_px + kGap);
  l.height = kGap + l.rows * (tile_h + kGap);
  for (int i = 0; i < parts_ct; ++i) {
    OverviewLayout::Tile t;
    t.x = kGap + (i % l.columns) * (o.tile_px + kGap);
    t.y = kGap + (i / l.columns) * (tile_h + kGap);
    t.draw_size = o.tile_px;
    t.label_y = t.y + o.tile_px;
    t.label_h = kLabelStrip;
    l.tiles.push_back(t);
  }
  return l;
}

PartsOverview render_parts_overview(const Item& item, const fs::path& work_dir,
                                    const OverviewOptions& options) {
  if (options.tile_px < 64 || options.tile_px > 2048 || options.supersample < 1 ||
      options.supersample > 4)
    throw std::invalid_argument("overview: tile_px must be in [64, 2048], supersample in [1, 4]");
  PartsOverview out;
  out.item = item.id();
  std::vector<std::string> hashes;
  const std::string key = overview_key(item, options, work_dir, &hashes);
  out.image = work_dir / "overviews" / (key.substr(0, 16) + ".png");

  for (int i = 0; i < item.parts_ct; ++i) {
    if (hashes[i] == "missing" || hashes[i] == "unreadable") out.placeholder_parts.push_back(i);
  }
  std::error_code ec;
  if (fs::exists(out.image, ec)) {
    // The key names the exact inputs, so only the warnings need recomputing; a mesh that
    // read but did not parse is recorded beside the image.
    out.cached = true;
    const fs::path note = fs::path(out.image).replace_extension(".placeholders");
    if (fs::exists(note, ec)) {
      out.placeholder_parts.clear();
      std::istringstream in(read_file(note));
      for (int p; in >> p;) out.placeholder_parts.push_back(p);
    }
    for (int p : out.placeholder_parts)
      out.warnings.push_back(item.id() + ": part_" + std::to_string(p) +
                             ": mesh missing or unreadable; drawn as a placeholder tile");
    return out;
  }

  // Read every mesh; why a part is drawn as a placeholder, per part (empty: drawn).
  std::vector<std::optional<TriangleMesh>> meshes(item.parts_ct);
  std::vector<std::string> problem(item.parts_ct);
  for (int i = 0; i < item.parts_ct; ++i) {
    const fs::path p =
        i < static_cast<int>(item.assets.meshes.size()) ? item.assets.meshes[i] : fs::path();
    if (p.empty()) {
      problem[i] = "mesh file missing";
      continue;
    }
    try {
      meshes[i] = load_mesh(p);
    } catch (const plugin::LoadError&) {
      throw;  // no mesh can be read: not this part's fault, and nothing is cached
    } catch (const std::exception& e) {
      problem[i] = e.what();
    }
  }
  std::vector<const TriangleMesh*> drawn(item.parts_ct, nullptr);
  for (int i = 0; i < item.parts_ct; ++i)
    if (meshes[i]) drawn[i] = &*meshes[i];

  const OverviewDrawing drawing =
      render_plugin("rendering parts overviews")
          .draw_parts_overview(drawn, overview_layout(item.parts_ct, options), options);
  for (int i : drawing.empty_parts) problem[i] = item.assets.meshes[i].string() + ": no triangles";
  out.placeholder_parts.clear();
  for (int i = 0; i < item.parts_ct; ++i) {
    if (problem[i].empty()) continue;
    out.warnings.push_back(item.id() + ": part_" + std::to_string(i) + ": " + problem[i] +
                           "; drawn as a placeholder tile");
    out.placeholder_parts.push_back(i);
  }

  std::string note;
  for (int p : out.placeholder_parts) note += std::to_string(p) + "\n";
  write_file_atomic(fs::path(out.image).replace_extension(".placeholders"), note);
  write_file_atomic(out.image, drawing.png);
  // Its `rar-eval view` thumbnail now, as for pages (rar::cache_thumbnail); a failure costs
  // only the thumbnail.
  try {
    cache_thumbnail(work_dir, drawing.png, out.image.string());
  } catch (const std::exception& e) {
    rar::log::debug("{}: no thumbnail: {}", out.image.string(), e.what());
  }
  return out;
}

std::vector<OverviewResult> render_overviews(const std::vector<const Item*>& items,
                                             const fs::path& work_dir,
                                             const OverviewBatchOptions& options) {
  std::vector<OverviewResult> results(items.size());
  std::atomic<int> done{0}, failed{0};
  std::mutex progress_mutex;
  parallel_for(items.size(), options.workers, [&](std::size_t i) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      results[i].overview = render_parts_overview(*items[i], work_dir, options.overview);
    } catch (const plugin::LoadError&) {
      throw;  // a missing plugin fails every item alike: said once, by the caller
    } catch (const std::exception& e) {
      results[i].error = items[i]->id() + ": overview: " + e.what();
      ++failed;
    }
    results[i].seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::lock_guard<std::mutex> lock(progress_mutex);
    ++done;
    if (options.on_item) options.on_item(done, static_cast<int>(items.size()), failed);
  });
  FileHashCache::of_work_dir(work_dir).save();
  return results;
}

}  // namespace rar
