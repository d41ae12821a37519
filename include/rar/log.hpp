// Logging for every stage: rar::log::info("{} pages", n) formats with fmt and hands the
// text to spdlog's default logger (the sinks, pattern and level that main sets up).
//
// Why not spdlog::info directly: each file that calls spdlog's formatting templates
// compiles its whole logging path again (about 3.5 s of CPU per file at -O2, 36 files;
// docs/PERFORMANCE.md, "Build"). Here the templates are fmt's format-string check and
// fmt::vformat, which libfmt already holds compiled; the one call into spdlog is emit().
#pragma once

#include <fmt/format.h>

#include <string_view>

namespace rar::log {

enum class Level { kDebug, kInfo, kWarn, kError };

// Writes `message` at `level` through spdlog's default logger (dropped below its level).
void emit(Level level, std::string_view message);
// Whether a message at `level` would be written (to skip building an expensive one).
bool enabled(Level level);

template <class... Args>
void at(Level level, fmt::format_string<Args...> format, Args&&... args) {
  if (enabled(level)) emit(level, fmt::vformat(format, fmt::make_format_args(args...)));
}
template <class... Args>
void debug(fmt::format_string<Args...> format, Args&&... args) {
  at(Level::kDebug, format, std::forward<Args>(args)...);
}
template <class... Args>
void info(fmt::format_string<Args...> format, Args&&... args) {
  at(Level::kInfo, format, std::forward<Args>(args)...);
}
template <class... Args>
void warn(fmt::format_string<Args...> format, Args&&... args) {
  at(Level::kWarn, format, std::forward<Args>(args)...);
}
template <class... Args>
void error(fmt::format_string<Args...> format, Args&&... args) {
  at(Level::kError, format, std::forward<Args>(args)...);
}

}  // namespace rar::log
