// Pieces shared by the retrieval stage's implementation files; not part of the API.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "rar/retrieval.hpp"

namespace rar {

// The pages handed on for a retrieved item: {0} for the cover, every page for all; none
// when the page count is unknown (ItemDocument::kUnknownPageCount).
std::vector<int> pages_of(const ItemDocument& doc, PageScope scope);

std::unique_ptr<Retriever> make_faiss_retriever(const Corpus& corpus,
                                                const RetrievalOptions& options,
                                                std::unique_ptr<Embedder> embedder);

// SHA-256 of files, remembered in a JSON file by what stat() says of each file (absolute
// path, size, mtime in ns, inode), so an unchanged file is not read again: the CLIP
// checkpoint is 338 MB (hashing it cost ~2 s at every start) and the 105 manuals 86 MB.
// A file whose size, mtime or inode changed is hashed again. Like make or git's index,
// this trusts mtime: a rewrite that keeps size and nanosecond mtime is not noticed.
// An empty cache file means no cache (every call hashes). Not thread-safe.
class FileHashCache {
 public:
  explicit FileHashCache(std::filesystem::path cache_file);
  // Throws std::runtime_error naming the file when it cannot be read.
  std::string sha256(const std::filesystem::path& file);
  // Writes the cache (atomically) when a hash was added; a failure is only a warning.
  void save();

  struct Entry {  // the file as stat() saw it when it was hashed
    long long size = 0;
    long long mtime_ns = 0;
    unsigned long long inode = 0;
    std::string sha256;
  };

 private:
  std::filesystem::path cache_file_;
  std::map<std::string, Entry> entries_;  // by absolute path
  bool dirty_ = false;
};

// The cache file of a work dir: <work>/retrieval/file-hashes.json; empty for no work dir.
std::filesystem::path file_hash_cache_path(const std::filesystem::path& work_dir);

}  // namespace rar
