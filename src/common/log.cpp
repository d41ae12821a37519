// rar::log's one call into spdlog (include/rar/log.hpp says why it is one).
#include "rar/log.hpp"

#include <spdlog/spdlog.h>

namespace rar::log {
namespace {

spdlog::level::level_enum spdlog_level(Level level) {
  switch (level) {
    case Level::kDebug:
      return spdlog::level::debug;
    case Level::kInfo:
      return spdlog::level::info;
    case Level::kWarn:
      return spdlog::level::warn;
    case Level::kError:
      return spdlog::level::err;
  }
  return spdlog::level::info;
}

}  // namespace

void emit(Level level, std::string_view message) {
  spdlog::default_logger_raw()->log(spdlog_level(level), spdlog::string_view_t(message));
}

bool enabled(Level level) { return spdlog::default_logger_raw()->should_log(spdlog_level(level)); }

}  // namespace rar::log
