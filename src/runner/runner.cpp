#include "rar/runner.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>
#include <set>
#include <stdexcept>

#include "rar/metrics.hpp"
#include "rar/predictors.hpp"
#include "rar/util.hpp"
#include "runner/progress.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

std::string utc_now() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

// A served model name that is the requested one, or a dated snapshot of it
// (gpt-4o -> gpt-4o-2024-08-06), is not worth a warning.
bool same_model(const std::string& requested, const std::string& served) {
  return served.empty() || served == requested || served.rfind(requested + "-", 0) == 0;
}

// Adds one written line to the invocation's totals.
void count_line(RunTotals& totals, const json& line) {
  ++totals.done;
  const std::string status = line.value("status", "");
  if (status == "ok") ++totals.ok;
  if (status == "parse_error") ++totals.parse_errors;
  if (status == "truncated") ++totals.truncated;
  if (status == "api_error") ++totals.api_errors;
  if (status == "setup_error") ++totals.setup_errors;
  if (status == "skipped") ++totals.skipped;
  if (!line.contains("usage")) return;
  const json& cost = line.value("cost_usd", json());
  if (line.value("cached", false)) {
    ++totals.cache_hits;
    if (cost.is_number()) totals.cache_hits_cost_usd += cost.get<double>();
    return;
  }
  if (status == "api_error") return;  // no answer, nothing billed
  ++totals.billed_answers;
  totals.billed_prompt_tokens += line["usage"].value("prompt_tokens", 0L);
  totals.billed_cached_prompt_tokens += line["usage"].value("cached_prompt_tokens", 0L);
  totals.billed_completion_tokens += line["usage"].value("completion_tokens", 0L);
  if (cost.is_number()) totals.billed_cost_usd += cost.get<double>();
  totals.latencies_s.push_back(line.value("latency_s", 0.0));
}

}  // namespace

std::vector<RunConfig> expand_run_configs(const std::vector<std::string>& names,
                                          const std::vector<int>& ks,
                                          const std::vector<RetrievalScope>& scopes) {
  std::vector<std::string> expanded;
  for (const std::string& n : names) {
    if (n == "all")
      expanded.insert(expanded.end(), method_names().begin(), method_names().end());
    else
      expanded.push_back(n);
  }
  std::vector<RunConfig> out;
  std::set<std::string> seen;
  auto add = [&](RunConfig c) {
    if (seen.insert(c.id()).second) out.push_back(std::move(c));
  };
  for (const std::string& n : expanded) {
    if (is_predictor(n)) {
      add({{n, 0, RetrievalScope::kWithin}});
    } else if (const MethodSpec* spec = find_method(n)) {
      // The parameters a method does not take keep MethodConfig's defaults.
      std::vector<int> method_ks{MethodConfig{}.k};
      std::vector<RetrievalScope> method_scopes{MethodConfig{}.scope};
      if (spec->takes_k) {
        if (ks.empty()) throw std::invalid_argument(n + " needs at least one --k");
        for (int k : ks)
          if (k < 1) throw std::invalid_argument("--k values must be >= 1");
        method_ks = ks;
      }
      if (spec->takes_scope) method_scopes = scopes;
      for (int k : method_ks)
        for (RetrievalScope s : method_scopes) add({{n, k, s}});
    } else {
      std::string valid;
      for (const auto& m : method_names()) valid += " " + m;
      for (const auto& p : predictor_names()) valid += " " + p;
      throw std::invalid_argument("unknown method '" + n + "'; valid:" + valid + " all");
    }
  }
  return out;
}

std::pair<int, int> parse_shard(const std::string& spec) {
  auto slash = spec.find('/');
  try {
    if (slash != std::string::npos) {
      std::size_t used = 0;
      int i = std::stoi(spec.substr(0, slash), &used);
      if (used == slash) {
        std::string rest = spec.substr(slash + 1);
        int n = std::stoi(rest, &used);
        if (used == rest.size() && n >= 1 && i >= 0 && i < n) return {i, n};
      }
    }
  } catch (const std::exception&) {
  }
  throw std::invalid_argument("--shard must be i/n with 0 <= i < n, not '" + spec + "'");
}

std::vector<const Item*> shard_items(const std::vector<const Item*>& items, int index, int count) {
  std::vector<const Item*> out;
  for (std::size_t i = static_cast<std::size_t>(index); i < items.size();
       i += static_cast<std::size_t>(count))
    out.push_back(items[i]);
  return out;
}

Runner::Runner(const Dataset& dataset, RunnerOptions options, VlmClient* client,
               MaterialSource* materials, const PromptSet* prompts)
    : dataset_(dataset),
      options_(std::move(options)),
      client_(client),
      materials_(materials),
      prompts_(prompts) {}

RunTotals Runner::run(const std::vector<RunConfig>& configs, const std::vector<const Item*>& items,
                      const std::atomic<bool>& stop) {
  fs::create_directories(options_.out_dir);
  const fs::path results = options_.out_dir / "results.jsonl";
  ResultsFile existing = read_results(results);
  for (const json& run : existing.runs) {
    std::string fp = run.value("fingerprint", "");
    if (!options_.fingerprint.empty() && !fp.empty() && fp != options_.fingerprint)
      throw DataError(results.string() +
                      ": written with other model/sampling/image/prompt settings (fingerprint " +
                      fp.substr(0, 12) + ", now " + options_.fingerprint.substr(0, 12) +
                      "); resume with the same settings or choose another --out");
  }
  std::vector<std::string> ids;
  for (const RunConfig& c : configs) ids.push_back(c.id());
  // Made before the workers start: a predictor remembers per-item work across items.
  const SolverContext context{dataset_, client_, materials_, prompts_, options_.work_dir};
  std::vector<std::unique_ptr<Solver>> solvers;
  for (const RunConfig& c : configs) solvers.push_back(make_solver(c, context));
  DurableLog log(results);
  const std::string started_at = utc_now();
  const auto wall_started = Clock::now();
  log.append(json{{"type", "run"},
                  {"version", kResultsFormatVersion},
                  {"started_at", started_at},
                  {"fingerprint", options_.fingerprint},
                  {"configs", ids},
                  {"items", items.size()},
                  {"config", options_.effective_config}}
                 .dump(-1, ' ', false, json::error_handler_t::replace));  // paths need not be UTF-8

  RunTotals totals;
  std::vector<std::pair<const Solver*, const Item*>> tasks;
  for (const auto& solver : solvers)
    for (const Item* item : items) {
      ++totals.planned;
      const ResultLine* done = existing.find(solver->id(), item->id());
      if (done && done->is_final())
        ++totals.resumed;
      else
        tasks.emplace_back(solver.get(), item);
    }
  if (totals.resumed > 0 && !options_.quiet)
    spdlog::info("resuming: {} of {} (config, item) pairs already finished in {}", totals.resumed,
                 totals.planned, results.string());

  std::mutex mu;
  Progress progress(static_cast<int>(tasks.size()), options_.progress_bar, options_.quiet);
  std::atomic<bool> tripped{false};  // the circuit breaker
  int consecutive_api_errors = 0;
  bool warned_model = false;
  const auto started = Clock::now();
  parallel_for(tasks.size(), std::max(1u, options_.workers), [&](std::size_t i) {
    if (stop || tripped) return;
    const auto& [solver, item] = tasks[i];
    json line{
        {"type", "item"},     {"version", kResultsFormatVersion}, {"config", solver->id()},
        {"item", item->id()}, {"category", item->category},       {"parts_ct", item->parts_ct}};
    solver->solve(*item, line);
    if (line.value("status", "") == "cancelled") return;
    // Durable before it counts as done; outside `mu` (group commit). Text that is not UTF-8
    // (a server's error body, say) is written with U+FFFD rather than failing the line.
    log.append(line.dump(-1, ' ', false, json::error_handler_t::replace));
    std::lock_guard lock(mu);
    count_line(totals, line);
    const std::string status = line["status"];
    consecutive_api_errors = status == "api_error" ? consecutive_api_errors + 1 : 0;
    if (options_.max_consecutive_api_errors > 0 &&
        consecutive_api_errors >= options_.max_consecutive_api_errors && !tripped) {
      totals.breaker = fmt::format("{} pairs in a row ended in api_error (last: {})",
                                   consecutive_api_errors, line.value("reason", ""));
      tripped = true;
      if (client_) client_->cancel();  // in-flight requests end now and are not written
    }
    if (!warned_model && client_ && line.contains("served_model")) {
      const std::string served = line["served_model"];
      if (!same_model(client_->options().model, served)) {
        warned_model = true;
        spdlog::warn(
            "the server answers as model '{}', not the requested '{}'; results record both, "
            "and prices apply to the served model only",
            served, client_->options().model);
      }
    }
    progress.update(totals, line);
  });
  totals.wall_s = std::chrono::duration<double>(Clock::now() - started).count();
  totals.interrupted = (stop || tripped) && totals.done + totals.resumed < totals.planned;
  // The invocation's end, so that its wall time (from its run line, solvers made) is read
  // back; a resumed run adds one per segment. A killed run writes none.
  log.append(json{{"type", "run_end"},
                  {"version", kResultsFormatVersion},
                  {"started_at", started_at},
                  {"finished_at", utc_now()},
                  {"wall_s", std::chrono::duration<double>(Clock::now() - wall_started).count()},
                  {"lines", totals.done},
                  {"interrupted", totals.interrupted}}
                 .dump());
  return totals;
}

}  // namespace rar
