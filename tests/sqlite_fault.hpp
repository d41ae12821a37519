// A write failure inside SQLite, for the response-cache tests: every INSERT into a cache
// file's table fails with the message given, as a full disk or a read-only database would
// (tests run as root, where chmod stops no write, and no full file system is at hand).
#pragma once

#include <sqlite3.h>

#include <filesystem>
#include <stdexcept>
#include <string>

namespace rar::test {

// Creates the cache's table in `cache` when missing (the schema of src/vlm/cache.cpp) and
// a trigger that aborts each insert with `message`. Reads still work.
inline void fail_cache_writes(const std::filesystem::path& cache, const std::string& message) {
  sqlite3* db = nullptr;
  if (sqlite3_open(cache.c_str(), &db) != SQLITE_OK) {
    sqlite3_close(db);
    throw std::runtime_error("cannot open " + cache.string());
  }
  const std::string sql =
      "CREATE TABLE IF NOT EXISTS responses (key TEXT PRIMARY KEY, model TEXT NOT NULL, "
      "answer TEXT NOT NULL, created_at TEXT NOT NULL DEFAULT "
      "(strftime('%Y-%m-%dT%H:%M:%SZ','now')));"
      "CREATE TRIGGER fail_writes BEFORE INSERT ON responses BEGIN SELECT RAISE(ABORT, '" +
      message + "'); END;";
  char* error = nullptr;
  const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error);
  const std::string why = error ? error : "";
  sqlite3_free(error);
  sqlite3_close(db);
  if (rc != SQLITE_OK) throw std::runtime_error(cache.string() + ": " + why);
}

}  // namespace rar::test
