// The one progress display of every long command (prepare's pages and overviews, run's
// pairs): on a terminal, one status line redrawn in place; elsewhere, log lines.
#pragma once

#include <chrono>
#include <string>

namespace rar {

// How a command shows its progress: a redrawn bar (a terminal), log lines, or nothing.
enum class ProgressStyle { kBar, kLines, kQuiet };

// kBar when `flag` is "bar", or "auto" and stderr is a terminal; kQuiet when quiet; else
// kLines. `flag` is the --progress setting (auto, bar, plain).
ProgressStyle progress_style(const std::string& flag, bool quiet);

class ProgressBar {
 public:
  // `what` names the work ("pages", "run"); `total` the number of units.
  ProgressBar(std::string what, int total, ProgressStyle style);
  ~ProgressBar();  // ends a drawn bar's line
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  // `done` of total so far. A bar is redrawn (at most every 200 ms, always at the end) with
  // `status` after the count; as lines, `line` is logged when given, else "what: done/total
  // status" at every tenth of the work.
  void update(int done, const std::string& status, const std::string& line = "");

  // The estimated time left at `done` units, "1m05s" or "?" before the first.
  std::string eta(int done) const;

 private:
  using Clock = std::chrono::steady_clock;
  std::string what_;
  int total_;
  ProgressStyle style_;
  bool drawn_ = false;
  Clock::time_point start_ = Clock::now();
  Clock::time_point last_draw_{};
};

// "42s", "3m07s", "1h05m"; "?" for a negative or non-finite time.
std::string human_seconds(double seconds);

}  // namespace rar
