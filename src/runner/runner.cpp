#include "rar/runner.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>
#include <set>
#include <stdexcept>

#include "rar/log.hpp"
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
void count_line(RunTotals& totals, const ResultLine& line) {
  ++totals.done;
  switch (line.status) {
    case Status::kOk:
      ++totals.ok;
      break;
    case Status::kParseError:
      ++totals.parse_errors;
      break;
    case Status::kTruncated:
      ++totals.truncated;
      break;
    case Status::kApiError:
      ++totals.api_errors;
      break;
    case Status::kSetupError:
      ++totals.setup_errors;
      break;
    case Status::kSkipped:
      ++totals.skipped;
      break;
  }
  if (!line.answer) return;
  const AnswerRecord& a = *line.answer;
  if (a.cached) {
    ++totals.cache_hits;
    totals.cache_hits_cost_usd += a.cost_usd.value_or(0);
    return;
  }
  if (line.status == Status::kApiError) return;  // no answer, nothing billed
  ++totals.billed_answers;
  if (a.batch) ++totals.billed_batch_answers;
  totals.billed_prompt_tokens += a.usage.prompt_tokens;
  totals.billed_cached_prompt_tokens += a.usage.cached_prompt_tokens;
  totals.billed_completion_tokens += a.usage.completion_tokens;
  totals.billed_reasoning_tokens += a.usage.reasoning_tokens;
  totals.billed_cost_usd += a.cost_usd.value_or(0);
  totals.latencies_s.push_back(a.latency_s);
}

}  // namespace

std::vector<RunConfig> expand_run_configs(const std::vector<std::string>& names,
                                          const std::vector<int>& ks,
                                          const std::vector<RetrievalScope>& scopes,
                                          const std::vector<std::string>& tasks) {
  for (const std::string& t : tasks)
    if (!find_task(t)) {
      std::string valid;
      for (const std::string& n : task_names()) valid += (valid.empty() ? "" : ", ") + n;
      throw std::invalid_argument("unknown task '" + t + "'; the tasks are: " + valid);
    }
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
  for (const std::string& task : tasks)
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
          for (RetrievalScope s : method_scopes) add({{n, k, s, task}});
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

std::vector<const Item*> run_items(const Dataset& dataset, const std::vector<std::string>& ids,
                                   long limit, int shard_index, int shard_count) {
  std::string joined;
  for (const std::string& id : ids) joined += (joined.empty() ? "" : ",") + id;
  std::vector<const Item*> items = dataset.select(joined.empty() ? "all" : joined);
  if (limit > 0 && items.size() > static_cast<std::size_t>(limit))
    items.resize(static_cast<std::size_t>(limit));
  return shard_count > 0 ? shard_items(items, shard_index, shard_count) : items;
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
  for (const RunRecord& run : existing.runs)
    check_resumable(run, results.string(), options_.config_settings, options_.fingerprint);
  std::vector<std::string> ids;
  for (const RunConfig& c : configs) ids.push_back(c.id());
  // Made before the workers start: a predictor remembers per-item work across items.
  const SolverContext context{dataset_, client_, materials_, prompts_, options_.work_dir};
  std::vector<std::unique_ptr<Solver>> solvers;
  for (const RunConfig& c : configs) solvers.push_back(make_solver(c, context));
  DurableLog log(results);
  const std::string started_at = utc_now();
  const auto wall_started = Clock::now();
  RunRecord run_line;
  run_line.started_at = started_at;
  run_line.fingerprint = options_.fingerprint;
  for (const auto& [config, settings] : options_.config_settings)
    run_line.fingerprints[config] = {settings_hex(settings), settings};
  run_line.configs = ids;
  run_line.items = static_cast<long>(items.size());
  run_line.config = options_.effective_config;
  // A setting's text that is not UTF-8 (a work dir's name) is written with U+FFFD.
  log.append(run_line.to_json().dump(-1, ' ', false, json::error_handler_t::replace));

  RunTotals totals;
  // One task per (config, item, sample): the done-set of a resume is keyed by all three.
  struct Task {
    const Solver* solver;
    const Item* item;
    int sample;
  };
  std::vector<Task> tasks;
  for (const auto& solver : solvers)
    for (const Item* item : items)
      for (int sample = 0; sample < (solver->sampled() ? std::max(1, options_.samples) : 1);
           ++sample) {
        ++totals.planned;
        const ResultLine* done = existing.find(solver->id(), item->id(), sample);
        if (done && done->is_final())
          ++totals.resumed;
        else
          tasks.push_back({solver.get(), item, sample});
      }
  if (totals.resumed > 0 && !options_.quiet)
    rar::log::info("resuming: {} of {} (config, item{}) pairs already finished in {}",
                   totals.resumed, totals.planned, options_.samples > 1 ? ", sample" : "",
                   results.string());

  std::mutex mu;
  Progress progress(static_cast<int>(tasks.size()), options_.progress);
  std::atomic<bool> tripped{false};  // the circuit breaker
  int consecutive_api_errors = 0;
  bool warned_model = false;
  std::string log_error;  // why results.jsonl could not be appended to
  const auto started = Clock::now();
  parallel_for(tasks.size(), std::max(1u, options_.workers), [&](std::size_t i) {
    if (stop || tripped || (client_ && client_->cost_capped())) return;
    const auto& [solver, item, sample] = tasks[i];
    std::optional<ResultLine> line = solver->solve_sample(*item, sample);
    if (!line) return;  // cancelled: the run is stopping
    // Durable before it counts as done; outside `mu` (group commit). Text that is not UTF-8
    // (a server's error body, say) is written with U+FFFD rather than failing the line.
    try {
      log.append(line->to_json().dump(-1, ' ', false, json::error_handler_t::replace));
    } catch (const std::runtime_error& e) {
      // A full disk or the file size limit: no later line can be kept either, so stop
      // asking (and paying) now; what is on disk stays and a resume asks the rest.
      std::lock_guard lock(mu);
      if (log_error.empty()) log_error = e.what();
      tripped = true;
      if (client_) client_->cancel();
      return;
    }
    std::lock_guard lock(mu);
    count_line(totals, *line);
    consecutive_api_errors = line->status == Status::kApiError ? consecutive_api_errors + 1 : 0;
    if (options_.max_consecutive_api_errors > 0 &&
        consecutive_api_errors >= options_.max_consecutive_api_errors && !tripped) {
      totals.breaker = fmt::format("{} pairs in a row ended in api_error (last: {})",
                                   consecutive_api_errors, line->reason);
      tripped = true;
      if (client_) client_->cancel();  // in-flight requests end now and are not written
    }
    if (!warned_model && client_ && line->answer) {
      const std::string& served = line->answer->served_model;
      if (!same_model(client_->options().model, served)) {
        warned_model = true;
        rar::log::warn(
            "the server answers as model '{}', not the requested '{}'; results record both, "
            "and prices apply to the served model only",
            served, client_->options().model);
      }
    }
    progress.update(totals, *line);
  });
  if (!log_error.empty())
    throw std::runtime_error("stopped: " + log_error +
                             ". Every line written before is kept; make room, then run the same "
                             "command to resume");
  totals.wall_s = std::chrono::duration<double>(Clock::now() - started).count();
  const bool capped = client_ && client_->cost_capped();
  if (capped) totals.cost_cap_usd = options_.max_cost_usd;
  totals.interrupted = (stop || tripped || capped) && totals.done + totals.resumed < totals.planned;
  // The invocation's end, so that its wall time (from its run line, solvers made) is read
  // back; a resumed run adds one per segment. A killed run writes none.
  RunEndRecord end;
  end.started_at = started_at;
  end.finished_at = utc_now();
  end.wall_s = std::chrono::duration<double>(Clock::now() - wall_started).count();
  end.lines = totals.done;
  end.interrupted = totals.interrupted;
  if (capped) end.stopped_at_cost_cap = options_.max_cost_usd;
  if (client_) {
    totals.rate = client_->rate_report();
    if (totals.rate->adaptive) end.rate = totals.rate->to_json();
  }
  log.append(end.to_json().dump());
  return totals;
}

}  // namespace rar
