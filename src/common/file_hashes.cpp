#include "rar/file_hashes.hpp"

#include <sys/stat.h>

#include <memory>
#include <nlohmann/json.hpp>

#include "rar/log.hpp"
#include "rar/util.hpp"

namespace fs = std::filesystem;

namespace rar {
namespace {

constexpr int kHashCacheVersion = 1;

// What stat() says of a file; false when it cannot be stat'ed.
bool identify(const fs::path& file, FileHashCache::Entry& e) {
  struct stat st {};
  if (::stat(file.c_str(), &st) != 0) return false;
  e.size = static_cast<long long>(st.st_size);
  e.mtime_ns = static_cast<long long>(st.st_mtim.tv_sec) * 1000000000LL + st.st_mtim.tv_nsec;
  e.inode = static_cast<unsigned long long>(st.st_ino);
  return true;
}

std::map<std::string, FileHashCache::Entry> read_entries(const fs::path& cache_file) {
  std::map<std::string, FileHashCache::Entry> entries;
  std::error_code ec;
  if (cache_file.empty() || !fs::exists(cache_file, ec)) return entries;
  try {
    const auto j = nlohmann::json::parse(read_file(cache_file));
    if (j.at("version").get<int>() != kHashCacheVersion) return entries;
    for (const auto& f : j.at("files"))
      entries[f.at("path").get<std::string>()] = {
          f.at("size").get<long long>(), f.at("mtime_ns").get<long long>(),
          f.at("inode").get<unsigned long long>(), f.at("sha256").get<std::string>()};
  } catch (const std::exception& e) {  // a damaged cache only costs the hashing
    rar::log::debug("ignoring unusable file-hash cache {}: {}", cache_file.string(), e.what());
    entries.clear();
  }
  return entries;
}

}  // namespace

fs::path file_hash_cache_path(const fs::path& work_dir) {
  return work_dir.empty() ? fs::path() : work_dir / "file-hashes.json";
}

FileHashCache::FileHashCache(fs::path cache_file)
    : cache_file_(std::move(cache_file)), entries_(read_entries(cache_file_)) {}

FileHashCache::~FileHashCache() = default;

FileHashCache& FileHashCache::of_work_dir(const fs::path& work_dir) {
  // Saved by their destructors' owner at exit: a static map of caches that outlives main.
  struct Registry {
    std::mutex mu;
    std::map<fs::path, std::unique_ptr<FileHashCache>> caches;
    ~Registry() {
      for (auto& [dir, cache] : caches) cache->save();
    }
  };
  static Registry registry;
  const fs::path key = work_dir.empty() ? fs::path() : fs::absolute(work_dir).lexically_normal();
  std::lock_guard lock(registry.mu);
  auto& slot = registry.caches[key];
  if (!slot) slot = std::make_unique<FileHashCache>(file_hash_cache_path(key));
  return *slot;
}

std::string FileHashCache::sha256(const fs::path& file) {
  Entry now;
  const bool known = !cache_file_.empty() && identify(file, now);
  const std::string path = fs::absolute(file).lexically_normal().string();
  if (known) {
    std::lock_guard lock(mu_);
    if (auto it = entries_.find(path); it != entries_.end()) {
      const Entry& e = it->second;
      if (e.size == now.size && e.mtime_ns == now.mtime_ns && e.inode == now.inode) return e.sha256;
    }
  }
  now.sha256 = sha256_file(file);  // throws naming the file; outside the lock
  if (known) {
    std::lock_guard lock(mu_);
    entries_[path] = now;
    added_[path] = now;
  }
  return now.sha256;
}

void FileHashCache::save() {
  std::lock_guard lock(mu_);
  if (added_.empty() || cache_file_.empty()) return;
  std::map<std::string, Entry> merged = read_entries(cache_file_);
  for (const auto& [path, e] : added_) merged[path] = e;
  nlohmann::json files = nlohmann::json::array();
  for (const auto& [path, e] : merged)
    files.push_back({{"path", path},
                     {"size", e.size},
                     {"mtime_ns", e.mtime_ns},
                     {"inode", e.inode},
                     {"sha256", e.sha256}});
  try {
    write_file_atomic(cache_file_,
                      nlohmann::json{{"version", kHashCacheVersion}, {"files", files}}.dump(1));
    added_.clear();
  } catch (const std::exception& e) {
    rar::log::warn("cannot save the file-hash cache {}: {}", cache_file_.string(), e.what());
  }
}

}  // namespace rar
