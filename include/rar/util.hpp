// Small pieces every stage shares: content hashes, whole-file I/O, durable appends and a
// bounded parallel loop. Kept here so that no stage writes its own.
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>
#include <string_view>

namespace rar {

// SHA-256 as 64 lower-case hex digits.
std::string sha256_hex(std::string_view bytes);
std::string sha256_file(const std::filesystem::path& path);  // throws std::runtime_error

// Whole-file read; throws std::runtime_error naming the file.
std::string read_file(const std::filesystem::path& path);

// Writes through a temporary file in the same directory and renames it into place, so a
// reader never sees a half-written file. Creates parent directories.
void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);

// Appends one line (a '\n' is added) and fsyncs, so a crash loses at most this line.
void append_line_durable(const std::filesystem::path& path, std::string_view line);

// Runs body(i) for i in [0, n) on at most `workers` threads (0 = hardware concurrency).
// The first exception thrown by any body is rethrown after all threads stop.
void parallel_for(std::size_t n, unsigned workers, const std::function<void(std::size_t)>& body);

}  // namespace rar
