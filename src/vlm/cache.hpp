// The response cache: one SQLite table of successful answers keyed by request hash.
// Several processes (shards on one machine) may share the file: WAL mode + busy timeout.
#pragma once

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

struct sqlite3;

namespace rar::vlm_detail {

class ResponseCache {
 public:
  // Opens or creates the file with mode 0600 (an existing file is tightened to 0600).
  // Throws std::runtime_error naming the file.
  explicit ResponseCache(const std::filesystem::path& path);
  ~ResponseCache();  // closes the database
  ResponseCache(const ResponseCache&) = delete;
  ResponseCache& operator=(const ResponseCache&) = delete;

  // The stored answer document for `key`, if any.
  std::optional<std::string> get(const std::string& key);
  // Stores (or replaces) the answer document for `key`.
  void put(const std::string& key, const std::string& model, const std::string& answer);

 private:
  struct Close {
    void operator()(sqlite3* db) const;  // sqlite3_close
  };
  std::filesystem::path path_;
  std::unique_ptr<sqlite3, Close> db_;
  std::mutex mu_;
};

}  // namespace rar::vlm_detail
