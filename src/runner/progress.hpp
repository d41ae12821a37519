// The run's progress: one redrawn status line on a terminal, else one log line per
// finished pair. Internal to the runner stage.
#pragma once

#include <chrono>

#include "rar/runner.hpp"

namespace rar {

class Progress {
 public:
  Progress(int total, bool bar, bool quiet) : total_(total), bar_(bar), quiet_(quiet) {}
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;
  // After each written line, with the totals so far.
  void update(const RunTotals& totals, const ResultLine& line);

 private:
  using Clock = std::chrono::steady_clock;
  int total_;
  bool bar_, quiet_;
  bool drawn_ = false;
  Clock::time_point start_ = Clock::now();
  Clock::time_point last_draw_{};
};

}  // namespace rar
