// The work dir's index (<work>/index.json): which files were made for each item.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/assets.hpp"
#include "rar/util.hpp"

namespace rar {
namespace fs = std::filesystem;
namespace {

// An exclusive flock on <work>/index.json.lock for the read-merge-write of the index.
class IndexLock {
 public:
  explicit IndexLock(const fs::path& work_dir) {
    fs::create_directories(work_dir);
    const fs::path p = work_dir / "index.json.lock";
    fd_ = ::open(p.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error(p.string() + ": cannot open the index lock");
    ::flock(fd_, LOCK_EX);
  }
  ~IndexLock() {
    ::flock(fd_, LOCK_UN);
    ::close(fd_);
  }
  IndexLock(const IndexLock&) = delete;
  IndexLock& operator=(const IndexLock&) = delete;

 private:
  int fd_ = -1;
};

// A path as the index stores it: relative to the work dir when it lies under it.
std::string index_path(const fs::path& work_abs, const fs::path& p) {
  const fs::path a = fs::absolute(p).lexically_normal();
  const fs::path rel = a.lexically_relative(work_abs);
  if (!rel.empty() && *rel.begin() != "..") return rel.generic_string();
  return a.generic_string();
}

nlohmann::json read_index_json(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) return nlohmann::json::object();
  auto j = nlohmann::json::parse(read_file(file), nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("items") || !j["items"].is_object())
    throw DataError(file.string() +
                    ": not a work-dir index (expected {\"version\", \"items\": {...}})");
  return j;
}

}  // namespace

void update_work_index(const fs::path& work_dir, const WorkIndex& entries) {
  if (entries.empty()) return;
  const fs::path work_abs = fs::absolute(work_dir).lexically_normal();
  IndexLock lock(work_dir);
  const fs::path file = work_dir / "index.json";
  nlohmann::json j = read_index_json(file);
  j["version"] = kWorkIndexVersion;
  if (!j.contains("items")) j["items"] = nlohmann::json::object();
  for (const auto& [id, e] : entries) {
    nlohmann::json& slot = j["items"][id];
    if (!slot.is_object()) slot = nlohmann::json::object();
    if (!e.overview.empty()) slot["overview"] = index_path(work_abs, e.overview);
    if (!e.pages.empty()) {
      nlohmann::json pages = nlohmann::json::array();
      for (const fs::path& p : e.pages) pages.push_back(index_path(work_abs, p));
      slot["pages"] = std::move(pages);
    }
  }
  write_file_atomic(file, j.dump(1) + "\n");
}

WorkIndex read_work_index(const fs::path& work_dir) {
  const fs::path file = work_dir / "index.json";
  const nlohmann::json j = read_index_json(file);
  WorkIndex out;
  if (!j.contains("items")) return out;
  const fs::path work_abs = fs::absolute(work_dir).lexically_normal();
  auto resolve = [&](const nlohmann::json& v, const std::string& where) {
    if (!v.is_string()) throw DataError(file.string() + ": " + where + ": expected a path string");
    fs::path p = v.get<std::string>();
    return p.is_absolute() ? p : work_abs / p;
  };
  for (const auto& [id, e] : j["items"].items()) {
    if (!e.is_object()) throw DataError(file.string() + ": items." + id + ": expected an object");
    WorkIndexEntry w;
    if (e.contains("overview")) w.overview = resolve(e["overview"], "items." + id + ".overview");
    if (e.contains("pages")) {
      if (!e["pages"].is_array())
        throw DataError(file.string() + ": items." + id + ".pages: expected an array");
      for (const auto& p : e["pages"]) w.pages.push_back(resolve(p, "items." + id + ".pages"));
    }
    out.emplace(id, std::move(w));
  }
  return out;
}

}  // namespace rar
