#include "rar/progress.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>

#include "rar/log.hpp"

namespace rar {

ProgressStyle progress_style(const std::string& flag, bool quiet) {
  if (quiet) return ProgressStyle::kQuiet;
  if (flag == "bar" || (flag == "auto" && ::isatty(STDERR_FILENO))) return ProgressStyle::kBar;
  return ProgressStyle::kLines;
}

std::string human_seconds(double s) {
  if (s < 0 || !std::isfinite(s)) return "?";
  const int total = static_cast<int>(s + 0.5);
  if (total >= 3600) return fmt::format("{}h{:02}m", total / 3600, total / 60 % 60);
  if (total >= 60) return fmt::format("{}m{:02}s", total / 60, total % 60);
  return fmt::format("{}s", total);
}

ProgressBar::ProgressBar(std::string what, int total, ProgressStyle style)
    : what_(std::move(what)), total_(total), style_(style) {}

ProgressBar::~ProgressBar() {
  if (style_ == ProgressStyle::kBar && drawn_) std::fputs("\n", stderr);
}

std::string ProgressBar::eta(int done) const {
  if (done <= 0) return "?";
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  return human_seconds(elapsed / done * (total_ - done));
}

void ProgressBar::update(int done, const std::string& status, const std::string& line) {
  switch (style_) {
    case ProgressStyle::kQuiet:
      return;
    case ProgressStyle::kLines:
      if (!line.empty())
        rar::log::info("{}", line);
      else if (total_ > 0 && (done == total_ || done * 10 / total_ != (done - 1) * 10 / total_))
        rar::log::info("{}: {}/{}{}", what_, done, total_, status.empty() ? "" : " " + status);
      return;
    case ProgressStyle::kBar: {
      const auto now = Clock::now();
      if (done < total_ && now - last_draw_ < std::chrono::milliseconds(200)) return;
      last_draw_ = now;
      const int width = 24;
      const int filled = total_ > 0 ? width * std::min(done, total_) / total_ : width;
      std::fprintf(stderr, "\r\033[K%s [%s%s] %d/%d%s%s", what_.c_str(),
                   std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(), done,
                   total_, status.empty() ? "" : " ", status.c_str());
      std::fflush(stderr);
      drawn_ = true;
      return;
    }
  }
}

}  // namespace rar
