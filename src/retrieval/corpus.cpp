// Item documents from the dataset and the assets stage's outputs, page counts from the
// page manifests, and the file-hash cache both of those and the CLIP checkpoint use.
#include <spdlog/spdlog.h>
#include <sys/stat.h>

#include <nlohmann/json.hpp>
#include <unordered_map>

#include "rar/assets.hpp"
#include "rar/dataset.hpp"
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
// File-hash cache

namespace {

constexpr int kHashCacheVersion = 1;

// The stat() identity of a file, or "" when it cannot be stat'ed.
std::string file_key(const fs::path& file) {
  struct stat st {};
  if (::stat(file.c_str(), &st) != 0) return "";
  const long long mtime_ns =
      static_cast<long long>(st.st_mtim.tv_sec) * 1000000000LL + st.st_mtim.tv_nsec;
  return fs::absolute(file).lexically_normal().string() + "\n" + std::to_string(st.st_size) + "\n" +
         std::to_string(mtime_ns) + "\n" + std::to_string(st.st_ino);
}

}  // namespace

fs::path file_hash_cache_path(const fs::path& work_dir) {
  return work_dir.empty() ? fs::path() : work_dir / "retrieval" / "file-hashes.json";
}

FileHashCache::FileHashCache(fs::path cache_file) : cache_file_(std::move(cache_file)) {
  std::error_code ec;
  if (cache_file_.empty() || !fs::exists(cache_file_, ec)) return;
  try {
    const auto j = nlohmann::json::parse(read_file(cache_file_));
    if (j.at("version").get<int>() != kHashCacheVersion) return;
    for (const auto& e : j.at("files"))
      entries_[e.at("path").get<std::string>() + "\n" +
               std::to_string(e.at("size").get<long long>()) + "\n" +
               std::to_string(e.at("mtime_ns").get<long long>()) + "\n" +
               std::to_string(e.at("inode").get<unsigned long long>())] =
          e.at("sha256").get<std::string>();
  } catch (const std::exception& e) {  // a damaged cache only costs the hashing
    spdlog::debug("ignoring unusable file-hash cache {}: {}", cache_file_.string(), e.what());
    entries_.clear();
  }
}

std::string FileHashCache::sha256(const fs::path& file) {
  const std::string key = file_key(file);
  if (!key.empty() && !cache_file_.empty())
    if (auto it = entries_.find(key); it != entries_.end()) return it->second;
  std::string sha = sha256_file(file);  // throws naming the file
  if (!key.empty() && !cache_file_.empty()) {
    // One entry per path: the old identity of a changed file is dropped.
    const std::string path = key.substr(0, key.find('\n') + 1);
    for (auto it = entries_.lower_bound(path);
         it != entries_.end() && it->first.compare(0, path.size(), path) == 0;)
      it = entries_.erase(it);
    entries_[key] = sha;
    dirty_ = true;
  }
  return sha;
}

void FileHashCache::save() {
  if (!dirty_ || cache_file_.empty()) return;
  nlohmann::json files = nlohmann::json::array();
  for (const auto& [key, sha] : entries_) {
    std::vector<std::string> f;
    for (std::size_t start = 0;;) {
      const std::size_t nl = key.find('\n', start);
      f.push_back(key.substr(start, nl - start));
      if (nl == std::string::npos) break;
      start = nl + 1;
    }
    files.push_back({{"path", f.at(0)},
                     {"size", std::stoll(f.at(1))},
                     {"mtime_ns", std::stoll(f.at(2))},
                     {"inode", std::stoull(f.at(3))},
                     {"sha256", sha}});
  }
  try {
    write_file_atomic(cache_file_,
                      nlohmann::json{{"version", kHashCacheVersion}, {"files", files}}.dump(1));
    dirty_ = false;
  } catch (const std::exception& e) {
    spdlog::warn("cannot save the file-hash cache {}: {}", cache_file_.string(), e.what());
  }
}

// ---------------------------------------------------------------------------------------
// Page counts from the page manifests

namespace {

// Pages listed by a manifest of the PDF with this SHA-256, or -1. The assets stage names
// its cache dirs <sha256[:16]>-<dpi>dpi-<format>[...] and records the full hash inside.
int manifest_pages(const std::unordered_multimap<std::string, fs::path>& dirs,
                   const std::string& sha) {
  const auto [first, last] = dirs.equal_range(sha.substr(0, 16));
  for (auto it = first; it != last; ++it) {
    const fs::path manifest = it->second / "manifest.json";
    std::error_code ec;
    if (!fs::is_regular_file(manifest, ec)) continue;
    try {
      const auto j = nlohmann::json::parse(read_file(manifest));
      if (j.at("pdf_sha256").get<std::string>() != sha) continue;
      const auto n = j.at("pages").size();
      if (n > 0) return static_cast<int>(n);
    } catch (const std::exception& e) {
      spdlog::debug("ignoring unusable page manifest {}: {}", manifest.string(), e.what());
    }
  }
  return -1;
}

}  // namespace

std::vector<int> manifest_page_counts(const std::vector<const Item*>& items,
                                      const fs::path& work_dir) {
  std::vector<int> counts(items.size(), ItemDocument::kUnknownPageCount);
  std::error_code ec;
  if (work_dir.empty() || !fs::is_directory(work_dir / "pages", ec)) return counts;
  std::unordered_multimap<std::string, fs::path> dirs;  // sha256[:16] -> cache dir
  for (const auto& e : fs::directory_iterator(work_dir / "pages", ec)) {
    const std::string name = e.path().filename().string();
    if (name.size() > 17 && name[16] == '-') dirs.emplace(name.substr(0, 16), e.path());
  }
  FileHashCache hashes(file_hash_cache_path(work_dir));
  for (std::size_t i = 0; i < items.size(); ++i) {
    const Item& item = *items[i];
    if (item.assets.manuals.empty()) continue;
    int total = 0;
    for (const fs::path& pdf : item.assets.manuals) {
      int n = -1;
      try {
        n = manifest_pages(dirs, hashes.sha256(pdf));
      } catch (const std::exception& e) {
        spdlog::debug("item {}: {}", item.id(), e.what());
      }
      if (n < 0) {
        total = ItemDocument::kUnknownPageCount;
        break;
      }
      total += n;
    }
    counts[i] = total;
  }
  hashes.save();
  return counts;
}

}  // namespace rar
