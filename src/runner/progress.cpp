#include "runner/progress.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdio>
#include <string>

namespace rar {
namespace {

std::string human_seconds(double s) {
  if (s < 0 || !std::isfinite(s)) return "?";
  int total = static_cast<int>(s + 0.5);
  if (total >= 3600) return fmt::format("{}h{:02}m", total / 3600, total / 60 % 60);
  if (total >= 60) return fmt::format("{}m{:02}s", total / 60, total % 60);
  return fmt::format("{}s", total);
}

}  // namespace

Progress::~Progress() {
  if (bar_ && drawn_) std::fputs("\n", stderr);
}

void Progress::update(const RunTotals& t, const ResultLine& line) {
  if (quiet_) return;
  double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  double eta = t.done > 0 ? elapsed / t.done * (total_ - t.done) : -1;
  int failed = t.done - t.ok;
  long tokens = t.billed_prompt_tokens + t.billed_completion_tokens;
  if (!bar_) {
    std::string extra = line.status == Status::kOk && line.score
                            ? fmt::format(" f1={:.3f}", line.score->f1)
                            : " (" + line.reason + ")";
    spdlog::info("[{}/{}] {} {} {}{}", t.done, total_, line.config, line.item,
                 to_string(line.status), extra);
    return;
  }
  auto now = Clock::now();
  if (t.done < total_ && now - last_draw_ < std::chrono::milliseconds(200)) return;
  last_draw_ = now;
  const int width = 24;
  int filled = total_ > 0 ? width * t.done / total_ : width;
  std::fprintf(stderr, "\r\033[K[%s%s] %d/%d ok %d failed %d | %s tok | $%.2f | ETA %s",
               std::string(filled, '#').c_str(), std::string(width - filled, '.').c_str(), t.done,
               total_, t.ok, failed, fmt::format("{}", tokens).c_str(), t.billed_cost_usd,
               human_seconds(eta).c_str());
  std::fflush(stderr);
  drawn_ = true;
}

}  // namespace rar
