// The run's progress through the one progress display (rar/progress.hpp): a bar with the
// counts, tokens, cost and ETA, or one log line per finished pair. Internal to the runner.
#pragma once

#include "rar/progress.hpp"
#include "rar/runner.hpp"

namespace rar {

class Progress {
 public:
  Progress(int total, ProgressStyle style) : total_(total), bar_("run", total, style) {}
  // After each written line, with the totals so far.
  void update(const RunTotals& totals, const ResultLine& line);

 private:
  int total_;
  ProgressBar bar_;
};

}  // namespace rar
