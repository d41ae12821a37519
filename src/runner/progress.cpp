#include "runner/progress.hpp"

#include <fmt/format.h>

#include <string>

namespace rar {

void Progress::update(const RunTotals& t, const ResultLine& line) {
  const long tokens = t.billed_prompt_tokens + t.billed_completion_tokens;
  const std::string status =
      fmt::format("ok {} failed {} | {} tok | ${:.2f} | ETA {}", t.ok, t.done - t.ok, tokens,
                  t.billed_cost_usd, bar_.eta(t.done));
  const std::string extra = line.status == Status::kOk && line.score
                                ? fmt::format(" f1={:.3f}", line.score->f1)
                                : " (" + line.reason + ")";
  bar_.update(t.done, status,
              fmt::format("[{}/{}] {} {} {}{}", t.done, total_, line.config, line.item,
                          to_string(line.status), extra));
}

}  // namespace rar
