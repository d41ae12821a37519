// Small pieces every stage shares: content hashes, whole-file I/O, a durable append log and a
// bounded parallel loop. Kept here so that no stage writes its own.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>
#include <string_view>

namespace rar {

// SHA-256 as 64 lower-case hex digits.
std::string sha256_hex(std::string_view bytes);
std::string sha256_file(const std::filesystem::path& path);  // throws std::runtime_error
// Standard base64 with padding (images in requests).
std::string base64_encode(std::string_view bytes);
// These three load OpenSSL's libcrypto through the plugin librar_crypto.so on first use
// (include/rar/plugin.hpp), so that commands which never hash do not map it.

// `text` made safe to print on a terminal: valid UTF-8 and printable ASCII as they are;
// control characters (C0, DEL, C1) and bytes that are not UTF-8 as \xNN, so that a
// message quoting a damaged file neither garbles the terminal nor hides what was there.
std::string printable(std::string_view text);

// Whole-file read; throws std::runtime_error naming the file.
std::string read_file(const std::filesystem::path& path);

// Writes through a temporary file in the same directory and renames it into place, so a
// reader never sees a half-written file. Creates parent directories.
void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);

// An append-only file of lines written by many threads. append() returns once its line is
// written and fsynced; lines appended while a flush is under way go to disk together in
// the next one (group commit), so 16 workers finishing at once cost one or two fsyncs,
// not 16 in a row. A write or fsync error is sticky: that append and every later one
// throw std::runtime_error naming the file.
class DurableLog {
 public:
  // Opens for append (throws naming the file). A last line left without its newline by a
  // crash is ended first, so that new lines are never glued onto it.
  explicit DurableLog(const std::filesystem::path& path);
  ~DurableLog();
  DurableLog(const DurableLog&) = delete;
  DurableLog& operator=(const DurableLog&) = delete;

  void append(std::string_view line);  // a '\n' is added

 private:
  std::filesystem::path path_;
  int fd_ = -1;
  std::mutex mu_;
  std::condition_variable flushed_;
  std::string pending_;
  std::uint64_t queued_ = 0, durable_ = 0;
  bool flushing_ = false;
  std::string error_;
};

// Where prompt templates are looked for when no flag names a directory: $RAR_PROMPTS_DIR;
// else prompts/ beside the running executable, or ../share/rar-eval/prompts from it (an
// installed copy); else the source tree the binary was built from. The first that exists
// is returned (the last candidate when none does, so that errors name a real path).
std::filesystem::path default_prompts_dir();

// Runs body(i) for i in [0, n) on at most `workers` threads (0 = hardware concurrency).
// The first exception thrown by any body is rethrown after all threads stop.
void parallel_for(std::size_t n, unsigned workers, const std::function<void(std::size_t)>& body);

}  // namespace rar
