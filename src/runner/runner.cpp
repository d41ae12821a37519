#include "rar/runner.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <mutex>
#include <set>
#include <stdexcept>

#include "rar/metrics.hpp"
#include "rar/parse.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

json edges_json(const EdgeSet& edges) {
  json out = json::array();
  for (const Edge& e : edges) out.push_back({e.first, e.second});
  return out;
}

// The counts and every metric of the metric table (rar/metrics.hpp).
json metrics_json(const ItemScore& s) {
  json j = item_metrics_json(s);
  j.update({{"tp", s.tp}, {"fp", s.fp}, {"fn", s.fn}});
  return j;
}

std::string utc_now() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

std::string human_seconds(double s) {
  if (s < 0 || !std::isfinite(s)) return "?";
  int total = static_cast<int>(s + 0.5);
  if (total >= 3600) return fmt::format("{}h{:02}m", total / 3600, total / 60 % 60);
  if (total >= 60) return fmt::format("{}m{:02}s", total / 60, total % 60);
  return fmt::format("{}s", total);
}

// Progress: one redrawn status line on a terminal, else one log line per finished pair.
class Progress {
 public:
  Progress(int total, bool bar, bool quiet) : total_(total), bar_(bar), quiet_(quiet) {}
  ~Progress() {
    if (bar_ && drawn_) std::fputs("\n", stderr);
  }
  void update(const RunTotals& t, const json& line) {
    if (quiet_) return;
    double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
    double eta = t.done > 0 ? elapsed / t.done * (total_ - t.done) : -1;
    int failed = t.done - t.ok;
    long tokens = t.billed_prompt_tokens + t.billed_completion_tokens;
    if (!bar_) {
      std::string status = line.value("status", "");
      std::string extra = status == "ok"
                              ? fmt::format(" f1={:.3f}", line["metrics"]["f1"].get<double>())
                              : " (" + line.value("reason", "") + ")";
      spdlog::info("[{}/{}] {} {} {}{}", t.done, total_, line.value("config", ""),
                   line.value("item", ""), status, extra);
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

 private:
  int total_;
  bool bar_, quiet_;
  bool drawn_ = false;
  Clock::time_point start_ = Clock::now();
  Clock::time_point last_draw_{};
};

std::string fmt_cost(double usd) { return fmt::format("{:.4f}", usd); }

// The request settings a results line records, as the client sent them.
json params_json(const EndpointOptions& o) {
  return {{"temperature", o.temperature},
          {"max_tokens", o.max_tokens},
          {"top_p", o.top_p},
          {"seed", o.seed ? json(*o.seed) : json()},
          {"json_schema", o.json_schema},
          {"stream", o.stream}};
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
      add({{n, 0, RetrievalScope::kWithin}, true});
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
        for (RetrievalScope s : method_scopes) add({{n, k, s}, false});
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

json Runner::run_one(const RunConfig& config, const Item& item) const {
  json line{{"type", "item"},           {"version", kResultsFormatVersion},
            {"config", config.id()},    {"method", config.method.method},
            {"item", item.id()},        {"category", item.category},
            {"parts_ct", item.parts_ct}};
  if (!config.offline && config.method.method == "rag-images") {
    line["k"] = config.method.k;
    line["retrieval"] = to_string(config.method.scope);
  }
  auto finish = [&](const std::string& status, const std::string& reason, const EdgeSet& edges) {
    line["status"] = status;
    line["reason"] = reason;
    line["edges"] = edges_json(edges);
    line["metrics"] = metrics_json(score_item(item, edges));
    return line;
  };

  if (config.offline) {
    line["offline"] = true;
    try {
      return finish("ok", "", predictors_.at(config.method.method)->predict(item, dataset_));
    } catch (const std::exception& e) {  // an unreadable mesh: this item only
      return finish("skipped", e.what(), {});
    }
  }
  if (!client_ || !materials_ || !prompts_)
    return finish("setup_error", "no VLM endpoint configured", {});

  BuiltRequest built;
  try {
    built = RequestBuilder(*prompts_, *materials_).build(config.method, item);
  } catch (const MissingMaterial& e) {  // the item lacks it: asking again will not help
    return finish("skipped", e.what(), {});
  } catch (const std::exception& e) {
    return finish("setup_error", e.what(), {});
  }
  line["images"] = built.images;
  line["retrieved"] = built.retrieved;
  ChatResult r;
  try {
    r = client_->complete(built.request);
  } catch (const std::exception& e) {  // an image that cannot be read or encoded
    return finish("setup_error", e.what(), {});
  }
  if (!r.ok && client_->cancelled()) return json{{"status", "cancelled"}};
  const EndpointOptions& o = client_->options();
  line["model"] = o.model;
  line["served_model"] = r.served_model;
  if (!r.system_fingerprint.empty()) line["system_fingerprint"] = r.system_fingerprint;
  line["request_hash"] = r.request_hash;
  line["params"] = params_json(o);
  line["usage"] = {{"prompt_tokens", r.usage.prompt_tokens},
                   {"cached_prompt_tokens", r.usage.cached_prompt_tokens},
                   {"completion_tokens", r.usage.completion_tokens}};
  line["cost_usd"] = r.cost_known ? json(r.cost_usd) : json();
  line["latency_s"] = r.latency_s;
  line["elapsed_s"] = r.elapsed_s;
  line["cached"] = r.cached;
  line["attempts"] = r.attempts;
  line["finish_reason"] = r.finish_reason;
  if (!r.ok) {
    line["http_status"] = r.http_status;
    return finish("api_error", r.error, {});
  }
  line["raw_text"] = r.text;
  ParseResult p = parse_connections(r.text, item.id(), item.parts_ct);
  line["parse_strategy"] = to_string(p.strategy);
  line["dropped"] = {{"out_of_range", p.prediction.out_of_range},
                     {"self_loops", p.prediction.self_loops},
                     {"duplicates", p.prediction.duplicates},
                     {"malformed", p.malformed_entries}};
  // A cut answer is not final: asking again (more tokens, another sample) can complete it.
  // What it holds is scored meanwhile. One whose document happens to be complete is ok.
  if (r.truncated() && (!p.ok() || p.partial())) {
    line["partial"] = p.partial();
    std::size_t kept = p.prediction.edges.size();
    return finish("truncated",
                  fmt::format("the answer was cut at --max-tokens {} (finish_reason length); {}",
                              o.max_tokens,
                              p.partial() ? fmt::format("scored on the {} complete entries "
                                                        "before the cut",
                                                        kept)
                                          : "nothing before the cut could be read"),
                  p.prediction.edges);
  }
  if (!p.ok()) return finish("parse_error", p.error, {});
  return finish("ok", "", p.prediction.edges);
}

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
  PredictorOptions predictor_options;
  predictor_options.cache_dir = options_.work_dir;  // same cache as `rar-eval predictors`
  for (const RunConfig& c : configs)
    if (c.offline && !predictors_.count(c.method.method))
      predictors_[c.method.method] = make_predictor(c.method.method, predictor_options);
  DurableLog log(results);
  log.append(json{{"type", "run"},
                  {"version", kResultsFormatVersion},
                  {"started_at", utc_now()},
                  {"fingerprint", options_.fingerprint},
                  {"configs", ids},
                  {"items", items.size()},
                  {"config", options_.effective_config}}
                 .dump());

  RunTotals totals;
  std::vector<std::pair<const RunConfig*, const Item*>> tasks;
  for (const RunConfig& c : configs)
    for (const Item* item : items) {
      ++totals.planned;
      const ResultLine* done = existing.find(c.id(), item->id());
      if (done && done->is_final())
        ++totals.resumed;
      else
        tasks.emplace_back(&c, item);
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
    json line = run_one(*tasks[i].first, *tasks[i].second);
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
  return totals;
}

namespace {

struct Boards {
  std::vector<Scoreboard> methods, floors;
  std::vector<Table> extra;
};

Boards score_all(const ResultsFile& results, const std::vector<std::string>& config_ids,
                 const std::vector<const Item*>& items) {
  Boards b;
  Table status{"run_status",
               "Run status, parse strategies, tokens and cost",
               {"Config", "Served model", "Items", "OK", "Parse error", "Truncated", "API error",
                "Setup error", "Skipped", "Missing", "Strict", "Fenced", "Balanced", "Partial",
                "Prose", "Fallback share", "Prompt tok. (all answers)",
                "Completion tok. (all answers)", "List cost (USD, all answers)"},
               {},
               "Tokens and cost cover every answer in the table, from the server or the cache, "
               "whenever it was asked; cost is the list price from the price table (cached "
               "prompt tokens at its cached rate), empty when the served model has no price. "
               "What an invocation was billed is in its last output line. Served model: the "
               "`model` the server answered with. Fallback share = answers that were not the "
               "strict JSON document, over parsed answers. Truncated answers (cut at "
               "--max-tokens) are scored on their complete entries."};
  for (const std::string& id : config_ids) {
    std::map<std::string, Prediction> preds;
    std::map<std::string, int> count;
    long prompt = 0, completion = 0;
    double cost = 0;
    bool priced = false;
    std::set<std::string> served;
    for (const Item* item : items) {
      const ResultLine* result = results.find(id, item->id());
      if (!result) {
        ++count["missing"];
        continue;
      }
      const json& line = result->fields;
      const std::string& st = result->status;
      ++count[st];
      if (line.contains("parse_strategy"))
        ++count["strategy:" + line["parse_strategy"].get<std::string>()];
      if (const std::string m = line.value("served_model", ""); !m.empty()) served.insert(m);
      if (line.contains("usage")) {
        prompt += line["usage"].value("prompt_tokens", 0L);
        completion += line["usage"].value("completion_tokens", 0L);
      }
      if (line.contains("cost_usd") && line["cost_usd"].is_number()) {
        cost += line["cost_usd"].get<double>();
        priced = true;
      }
      if (!result->has_prediction() && st != "parse_error") continue;  // not answered
      Prediction p;
      p.item = item->id();
      p.edges = result->edges;
      preds[item->id()] = std::move(p);
    }
    Scoreboard board = score_method(id, items, preds);
    (is_predictor(id) ? b.floors : b.methods).push_back(std::move(board));
    int parsed = count["strategy:strict"] + count["strategy:fenced"] + count["strategy:balanced"] +
                 count["strategy:partial"] + count["strategy:prose"];
    int fallback = parsed - count["strategy:strict"];
    bool offline = is_predictor(id);
    auto num = [&](const std::string& k) { return std::to_string(count[k]); };
    std::string served_models;
    for (const std::string& m : served) served_models += (served_models.empty() ? "" : ", ") + m;
    status.rows.push_back(
        {id,
         offline                 ? "-"
         : served_models.empty() ? "?"
                                 : served_models,
         std::to_string(items.size()), num("ok"), num("parse_error"), num("truncated"),
         num("api_error"), num("setup_error"), num("skipped"), num("missing"),
         offline ? "-" : num("strategy:strict"), offline ? "-" : num("strategy:fenced"),
         offline ? "-" : num("strategy:balanced"), offline ? "-" : num("strategy:partial"),
         offline ? "-" : num("strategy:prose"),
         offline || parsed == 0 ? "-" : percent1(static_cast<double>(fallback) / parsed),
         offline ? "-" : std::to_string(prompt), offline ? "-" : std::to_string(completion),
         offline || !priced ? "-" : fmt_cost(cost)});
  }
  b.extra.push_back(std::move(status));
  return b;
}

}  // namespace

std::string results_tables_markdown(const ResultsFile& results,
                                    const std::vector<std::string>& config_ids,
                                    const std::vector<const Item*>& items) {
  Boards b = score_all(results, config_ids, items);
  std::vector<Table> tables = results_tables(b.methods, b.floors);
  tables.insert(tables.end(), b.extra.begin(), b.extra.end());
  return render_tables(tables, TableFormat::kMarkdown);
}

void write_tables(const fs::path& out_dir, const ResultsFile& results,
                  const std::vector<std::string>& config_ids, const std::vector<const Item*>& items,
                  const Dataset&) {
  Boards b = score_all(results, config_ids, items);
  std::vector<Table> tables = results_tables(b.methods, b.floors);
  tables.insert(tables.end(), b.extra.begin(), b.extra.end());
  write_file_atomic(out_dir / "tables.md", render_tables(tables, TableFormat::kMarkdown));
  write_file_atomic(out_dir / "tables.csv", render_tables(tables, TableFormat::kCsv));
  std::vector<Scoreboard> all = b.methods;
  all.insert(all.end(), b.floors.begin(), b.floors.end());
  json summary = scoreboards_json(all);
  summary["results_version"] = kResultsFormatVersion;
  write_file_atomic(out_dir / "summary.json", summary.dump(2) + "\n");
}

int merge_results(const std::vector<fs::path>& inputs, const fs::path& out_dir,
                  const Dataset& dataset) {
  ResultsFile merged;
  std::vector<std::string> config_order;
  std::string fingerprint;
  for (const fs::path& in : inputs) {
    fs::path file = fs::is_directory(in) ? in / "results.jsonl" : in;
    if (!fs::exists(file)) throw DataError("merge: " + file.string() + " does not exist");
    const ResultsFile r = read_results(file);
    for (const json& run : r.runs) {
      std::string fp = run.value("fingerprint", "");
      if (!fp.empty() && !fingerprint.empty() && fp != fingerprint)
        throw DataError("merge: " + file.string() +
                        " was written with other model/sampling/prompt settings than the "
                        "files before it");
      if (!fp.empty()) fingerprint = fp;
      for (const json& c : run.value("configs", json::array()))
        if (std::find(config_order.begin(), config_order.end(), c) == config_order.end())
          config_order.push_back(c);
    }
    merged.add(r);
  }
  for (const std::string& c : merged.configs)
    if (std::find(config_order.begin(), config_order.end(), c) == config_order.end())
      config_order.push_back(c);
  std::vector<const Item*> items;
  std::set<std::string> present;
  for (const auto& [key, line] : merged.lines) present.insert(line.item);
  for (const Item& item : dataset.items())
    if (present.count(item.id())) items.push_back(&item);
  for (const std::string& id : present)
    if (!dataset.find(id)) spdlog::warn("merge: item '{}' is not in the dataset; not scored", id);

  std::string text;
  for (const json& run : merged.runs) text += run.dump() + "\n";
  int lines = 0;
  for (const std::string& c : config_order)
    for (const Item* item : items)
      if (const ResultLine* line = merged.find(c, item->id())) {
        text += line->to_json().dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
        ++lines;
      }
  fs::create_directories(out_dir);
  write_file_atomic(out_dir / "results.jsonl", text);
  write_tables(out_dir, merged, config_order, items, dataset);
  return lines;
}

}  // namespace rar
