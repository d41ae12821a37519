// The run's tables (tables.md, tables.csv, summary.json) from its results file alone, and
// the merge of shard results.
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <set>

#include "rar/dir_lock.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {

using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

std::string fmt_cost(double usd) { return fmt::format("{:.4f}", usd); }

}  // namespace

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
    std::map<Status, int> count;
    std::map<std::string, int> strategy;
    int missing = 0;
    long prompt = 0, completion = 0;
    double cost = 0;
    bool priced = false;
    std::set<std::string> served;
    for (const Item* item : items) {
      const ResultLine* result = results.find(id, item->id());
      if (!result) {
        ++missing;
        continue;
      }
      ++count[result->status];
      if (!result->answer) continue;
      const AnswerRecord& a = *result->answer;
      if (!a.parse_strategy.empty()) ++strategy[a.parse_strategy];
      if (!a.served_model.empty()) served.insert(a.served_model);
      prompt += a.usage.prompt_tokens;
      completion += a.usage.completion_tokens;
      if (a.cost_usd) {
        cost += *a.cost_usd;
        priced = true;
      }
    }
    Scoreboard board = score_method(id, items, config_predictions(results, id, items));
    (is_predictor(id) ? b.floors : b.methods).push_back(std::move(board));
    int parsed = strategy["strict"] + strategy["fenced"] + strategy["balanced"] +
                 strategy["partial"] + strategy["prose"];
    int fallback = parsed - strategy["strict"];
    bool offline = is_predictor(id);
    auto num = [&](Status s) { return std::to_string(count[s]); };
    auto by = [&](const char* s) { return std::to_string(strategy[s]); };
    std::string served_models;
    for (const std::string& m : served) served_models += (served_models.empty() ? "" : ", ") + m;
    status.rows.push_back(
        {id,
         offline                 ? "-"
         : served_models.empty() ? "?"
                                 : served_models,
         std::to_string(items.size()), num(Status::kOk), num(Status::kParseError),
         num(Status::kTruncated), num(Status::kApiError), num(Status::kSetupError),
         num(Status::kSkipped), std::to_string(missing), offline ? "-" : by("strict"),
         offline ? "-" : by("fenced"), offline ? "-" : by("balanced"),
         offline ? "-" : by("partial"), offline ? "-" : by("prose"),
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
  const DirLock lock(out_dir, "this merge");  // no run or merge writes it meanwhile
  ResultsFile merged;
  std::vector<std::string> config_order;
  // What the files before a run line were asked with: per config (check_resumable), and
  // the legacy fingerprint of run lines that record nothing else.
  std::map<std::string, ConfigSettings> settings;
  std::string legacy;
  for (const fs::path& in : inputs) {
    fs::path file = fs::is_directory(in) ? in / "results.jsonl" : in;
    if (!fs::exists(file)) throw DataError("merge: " + file.string() + " does not exist");
    const ResultsFile r = read_results(file);
    for (const RunRecord& run : r.runs) {
      check_resumable(run, "merge: " + file.string(), settings, legacy,
                      "merge only files asked with the same settings");
      for (const auto& [config, fp] : run.fingerprints) settings.emplace(config, fp.settings);
      if (run.fingerprints.empty() && legacy.empty()) legacy = run.fingerprint;
      for (const std::string& c : run.configs)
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
  for (const RunRecord& run : merged.runs)
    text += run.to_json().dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
  for (const RunEndRecord& end : merged.run_ends) text += end.to_json().dump() + "\n";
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
