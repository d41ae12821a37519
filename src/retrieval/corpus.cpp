// Item documents from the dataset and the assets stage's outputs, page counts from the
// page manifests, and the file-hash cache both of those and the CLIP checkpoint use.
#include <sys/stat.h>

#include <nlohmann/json.hpp>
#include <optional>
#include <unordered_map>

#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/util.hpp"
#include "retrieval/internal.hpp"

namespace rar {

namespace fs = std::filesystem;

ItemDocument item_document(const Item& item, const ManualPages* pages,
                           const PartsOverview* overview) {
  ItemDocument d;
  d.id = item.id();
  d.category = item.category;
  d.name = item.name;
  if (pages) {
    d.page_count = static_cast<int>(pages->pages.size());
    for (const ManualPage& p : pages->pages) d.page_texts.push_back(p.text);
    if (const ManualPage* cover = pages->cover()) d.cover_image = cover->image;
  } else {
    d.page_count = ItemDocument::kUnknownPageCount;
  }
  if (overview) d.overview_image = overview->image;
  return d;
}

// ---------------------------------------------------------------------------------------
// The page manifests of the assets stage, read without opening a PDF

namespace {

// The version of the assets stage's manifest.json this reader knows (kPagesCacheVersion in
// src/assets/pages.cpp, docs/FORMATS.md). Any other version counts as not prepared, and
// the caller falls back to the assets stage, which owns the format.
constexpr int kPageManifestVersion = 1;

// The page cache dirs of a work dir by the PDF hash prefix their names start with: the
// assets stage names them <sha256[:16]>-<dpi>dpi-<format>[...] and records the full hash
// inside.
class PageManifests {
 public:
  explicit PageManifests(const fs::path& work_dir) {
    std::error_code ec;
    if (work_dir.empty() || !fs::is_directory(work_dir / "pages", ec)) return;
    for (const auto& e : fs::directory_iterator(work_dir / "pages", ec)) {
      const std::string name = e.path().filename().string();
      if (name.size() > 17 && name[16] == '-') dirs_.emplace(name.substr(0, 16), e.path());
    }
  }
  bool empty() const { return dirs_.empty(); }

  // The parsed manifest of the PDF with this hash, in the dir named `dir_name` (exact), or
  // in any dir of that PDF when `dir_name` is empty; null when there is none usable.
  nlohmann::json find(const std::string& sha, const std::string& dir_name, fs::path* dir) const {
    const auto [first, last] = dirs_.equal_range(sha.substr(0, 16));
    for (auto it = first; it != last; ++it) {
      if (!dir_name.empty() && it->second.filename() != dir_name) continue;
      const fs::path manifest = it->second / "manifest.json";
      std::error_code ec;
      if (!fs::is_regular_file(manifest, ec)) continue;
      try {
        auto j = nlohmann::json::parse(read_file(manifest));
        if (j.at("version").get<int>() != kPageManifestVersion ||
            j.at("pdf_sha256").get<std::string>() != sha || j.at("pages").empty())
          continue;
        if (dir) *dir = it->second;
        return j;
      } catch (const std::exception& e) {
        rar::log::debug("ignoring unusable page manifest {}: {}", manifest.string(), e.what());
      }
    }
    return nullptr;
  }

 private:
  std::unordered_multimap<std::string, fs::path> dirs_;  // sha256[:16] -> cache dir
};

// The manual's SHA-256 from the cache, or "" when it cannot be read (the assets stage
// reports unreadable manuals).
std::string manual_sha(FileHashCache& hashes, const Item& item, const fs::path& pdf) {
  try {
    return hashes.sha256(pdf);
  } catch (const std::exception& e) {
    rar::log::debug("item {}: {}", item.id(), e.what());
    return "";
  }
}

}  // namespace

std::vector<int> manifest_page_counts(const std::vector<const Item*>& items,
                                      const fs::path& work_dir) {
  std::vector<int> counts(items.size(), ItemDocument::kUnknownPageCount);
  const PageManifests manifests(work_dir);
  if (manifests.empty()) return counts;
  FileHashCache hashes(file_hash_cache_path(work_dir));
  for (std::size_t i = 0; i < items.size(); ++i) {
    const Item& item = *items[i];
    if (item.assets.manuals.empty()) continue;
    int total = 0;
    for (const fs::path& pdf : item.assets.manuals) {
      const std::string sha = manual_sha(hashes, item, pdf);
      const nlohmann::json j = sha.empty() ? nullptr : manifests.find(sha, "", nullptr);
      if (j.is_null()) {
        total = ItemDocument::kUnknownPageCount;
        break;
      }
      total += static_cast<int>(j.at("pages").size());
    }
    counts[i] = total;
  }
  hashes.save();
  return counts;
}

std::vector<std::optional<ManualPages>> prepared_manual_pages(const std::vector<const Item*>& items,
                                                              const fs::path& work_dir, int dpi) {
  std::vector<std::optional<ManualPages>> out(items.size());
  const PageManifests manifests(work_dir);
  if (manifests.empty()) return out;
  FileHashCache hashes(file_hash_cache_path(work_dir));
  for (std::size_t i = 0; i < items.size(); ++i) {
    const Item& item = *items[i];
    if (item.assets.manuals.empty()) continue;
    ManualPages pages;
    pages.item = item.id();
    bool complete = true;
    for (std::size_t k = 0; complete && k < item.assets.manuals.size(); ++k) {
      const fs::path& pdf = item.assets.manuals[k];
      const std::string sha = manual_sha(hashes, item, pdf);
      fs::path dir;
      const nlohmann::json j =
          sha.empty() ? nullptr
                      : manifests.find(
                            sha, sha.substr(0, 16) + "-" + std::to_string(dpi) + "dpi-png", &dir);
      complete = !j.is_null();
      try {
        for (std::size_t p = 0; complete && p < j.at("pages").size(); ++p) {
          const auto& e = j.at("pages")[p];
          ManualPage page;
          page.index = static_cast<int>(pages.pages.size());
          page.pdf = pdf;
          page.manual = static_cast<int>(k);
          page.page_in_pdf = e.at("page").get<int>();
          page.image = dir / e.at("image").get<std::string>();
          page.text_file = dir / e.at("text").get<std::string>();
          page.width = e.at("width").get<int>();
          page.height = e.at("height").get<int>();
          std::error_code ec;
          complete = fs::is_regular_file(page.image, ec);
          if (complete) page.text = read_file(page.text_file);
          pages.pages.push_back(std::move(page));
        }
      } catch (const std::exception& e) {  // a damaged entry: the assets stage redoes it
        rar::log::debug("item {}: page manifest in {}: {}", item.id(), dir.string(), e.what());
        complete = false;
      }
    }
    if (complete) {
      pages.cached = static_cast<int>(pages.pages.size());
      out[i] = std::move(pages);
    }
  }
  hashes.save();
  return out;
}

Corpus prepared_corpus(const std::vector<const Item*>& items, const fs::path& work_dir,
                       bool with_pages, int dpi, unsigned workers) {
  Corpus corpus;
  if (!with_pages) {
    const std::vector<int> counts = manifest_page_counts(items, work_dir);
    for (std::size_t i = 0; i < items.size(); ++i) {
      corpus.push_back(item_document(*items[i]));
      corpus.back().page_count = counts[i];
    }
    return corpus;
  }
  std::vector<std::optional<ManualPages>> pages = prepared_manual_pages(items, work_dir, dpi);
  std::vector<const Item*> missing;
  for (std::size_t i = 0; i < items.size(); ++i)
    if (!pages[i]) missing.push_back(items[i]);
  if (!missing.empty()) {
    PageRenderOptions po;
    po.dpi = dpi;
    po.workers = workers;
    rar::log::info("preparing manual pages of {} items in {}", missing.size(), work_dir.string());
    std::vector<ManualPages> rendered = render_manual_pages(missing, work_dir, po);
    for (std::size_t i = 0, r = 0; i < items.size(); ++i)
      if (!pages[i]) pages[i] = std::move(rendered[r++]);
  }
  for (std::size_t i = 0; i < items.size(); ++i) {
    for (const std::string& e : pages[i]->errors) rar::log::warn("{}", e);
    corpus.push_back(item_document(*items[i], &*pages[i]));
  }
  return corpus;
}

}  // namespace rar
