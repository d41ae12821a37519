// SHA-256 of files, remembered in the work dir by what stat() says of each file, so that an
// unchanged file is not read again. Content-addressed caches key on these hashes: the CLIP
// checkpoint (338 MB), the manuals (86 MB) and the part meshes (158 MB, hashed for every
// overview key of every run before this cache).
#pragma once

#include <filesystem>
#include <map>
#include <mutex>
#include <string>

namespace rar {

// Entries are keyed by absolute path and hold (size, mtime in ns, inode); a file whose size,
// mtime or inode changed is hashed again. Like make or git's index, this trusts mtime: a
// rewrite that keeps size and nanosecond mtime is not noticed. Thread-safe.
class FileHashCache {
 public:
  // Reads `cache_file` if it exists (a damaged one counts as empty); an empty path means no
  // cache (every call hashes, save() does nothing).
  explicit FileHashCache(std::filesystem::path cache_file);
  // The process's cache of a work dir, shared by the stages that hash the same files and
  // saved at exit when it gained entries (and by save()). Empty work dir: no cache.
  static FileHashCache& of_work_dir(const std::filesystem::path& work_dir);

  // Throws std::runtime_error naming the file when it cannot be read.
  std::string sha256(const std::filesystem::path& file);
  // Writes the entries added since the last save, merged into what the file holds now (so
  // that two caches of one file, in one process or two, keep each other's entries),
  // atomically. A failure is only a warning: it costs the hashing next time.
  void save();
  ~FileHashCache();

  struct Entry {  // the file as stat() saw it when it was hashed
    long long size = 0;
    long long mtime_ns = 0;
    unsigned long long inode = 0;
    std::string sha256;
  };

 private:
  std::filesystem::path cache_file_;
  std::mutex mu_;
  std::map<std::string, Entry> entries_;  // by absolute path
  std::map<std::string, Entry> added_;    // since the last save
};

// The cache file of a work dir: <work>/file-hashes.json; empty for no work dir.
std::filesystem::path file_hash_cache_path(const std::filesystem::path& work_dir);

}  // namespace rar
