#include "cache.hpp"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace rar::vlm_detail {
namespace {

std::runtime_error sql_error(const std::filesystem::path& path, sqlite3* db, const char* what) {
  return std::runtime_error(std::string("response cache ") + path.string() + ": " + what + ": " +
                            (db ? sqlite3_errmsg(db) : "out of memory"));
}

// Why a cache could not be opened, with the hint that fits the cause: a file that is not
// SQLite is another file (choose another), anything else is the file system refusing
// writes (a read-only or full work dir), where "not a rar-eval cache?" would send the
// reader the wrong way.
std::runtime_error open_error(const std::filesystem::path& path, int code, const std::string& why) {
  const int primary = code & 0xff;
  if (primary == SQLITE_NOTADB || primary == SQLITE_CORRUPT)
    return std::runtime_error("response cache " + path.string() + ": " + why +
                              " (not a rar-eval cache? use --cache to choose another file)");
  const std::string dir = path.has_parent_path() ? path.parent_path().string() : std::string(".");
  return std::runtime_error("response cache " + path.string() + " cannot be written: " + why +
                            " (SQLite needs to write the file and create its -wal and -shm "
                            "files in " +
                            dir +
                            ": is it read-only or full? choose a writable file with --cache, "
                            "or run with --no-cache)");
}

// A statement that finalizes itself.
struct Statement {
  sqlite3_stmt* stmt = nullptr;
  ~Statement() { sqlite3_finalize(stmt); }
};

}  // namespace

void ResponseCache::Close::operator()(sqlite3* db) const { sqlite3_close(db); }

ResponseCache::ResponseCache(const std::filesystem::path& path) : path_(path) {
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  // Create the file ourselves so that it is never, even briefly, readable by others.
  int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) throw open_error(path, SQLITE_CANTOPEN, std::strerror(errno));
  ::fchmod(fd, 0600);
  ::close(fd);
  // sqlite3_open_v2 may hand back a handle even when it fails; db_ closes it either way.
  sqlite3* db = nullptr;
  int rc =
      sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_FULLMUTEX, nullptr);
  db_.reset(db);
  if (rc != SQLITE_OK)
    throw open_error(path, rc, db_ ? sqlite3_errmsg(db_.get()) : "out of memory");
  sqlite3_busy_timeout(db_.get(), 30000);
  const char* setup =
      "PRAGMA journal_mode=WAL;"
      "PRAGMA synchronous=NORMAL;"
      "CREATE TABLE IF NOT EXISTS responses ("
      "  key TEXT PRIMARY KEY,"
      "  model TEXT NOT NULL,"
      "  answer TEXT NOT NULL,"
      "  created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ','now')));";
  char* msg = nullptr;
  if (sqlite3_exec(db_.get(), setup, nullptr, nullptr, &msg) != SQLITE_OK) {
    std::string text = msg ? msg : "unknown error";
    sqlite3_free(msg);
    throw open_error(path, sqlite3_extended_errcode(db_.get()), text);
  }
}

ResponseCache::~ResponseCache() = default;

std::optional<std::string> ResponseCache::get(const std::string& key) {
  std::lock_guard lock(mu_);
  Statement s;
  if (sqlite3_prepare_v2(db_.get(), "SELECT answer FROM responses WHERE key = ?1", -1, &s.stmt,
                         nullptr) != SQLITE_OK)
    throw sql_error(path_, db_.get(), "prepare");
  sqlite3_bind_text(s.stmt, 1, key.data(), static_cast<int>(key.size()), SQLITE_TRANSIENT);
  int rc = sqlite3_step(s.stmt);
  if (rc == SQLITE_ROW) {
    const auto* text = reinterpret_cast<const char*>(sqlite3_column_text(s.stmt, 0));
    return std::string(text ? text : "", sqlite3_column_bytes(s.stmt, 0));
  }
  if (rc != SQLITE_DONE) throw sql_error(path_, db_.get(), "read");
  return std::nullopt;
}

void ResponseCache::put(const std::string& key, const std::string& model,
                        const std::string& answer) {
  std::lock_guard lock(mu_);
  Statement s;
  if (sqlite3_prepare_v2(db_.get(),
                         "INSERT OR REPLACE INTO responses (key, model, answer) "
                         "VALUES (?1, ?2, ?3)",
                         -1, &s.stmt, nullptr) != SQLITE_OK)
    throw sql_error(path_, db_.get(), "prepare");
  sqlite3_bind_text(s.stmt, 1, key.data(), static_cast<int>(key.size()), SQLITE_TRANSIENT);
  sqlite3_bind_text(s.stmt, 2, model.data(), static_cast<int>(model.size()), SQLITE_TRANSIENT);
  sqlite3_bind_text(s.stmt, 3, answer.data(), static_cast<int>(answer.size()), SQLITE_TRANSIENT);
  if (sqlite3_step(s.stmt) != SQLITE_DONE) throw sql_error(path_, db_.get(), "write");
}

}  // namespace rar::vlm_detail
