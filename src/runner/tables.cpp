// The run's tables (tables.md, tables.csv, summary.json) from its results file alone, and
// the merge of shard results.
#include <fmt/format.h>

#include <algorithm>
#include <nlohmann/json.hpp>
#include <set>

#include "rar/dir_lock.hpp"
#include "rar/log.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/runner.hpp"
#include "rar/tree.hpp"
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
  std::vector<TreeRow> trees;  // the tree configs' rows and the tree floors
};

Boards score_all(const ResultsFile& results, const std::vector<std::string>& config_ids,
                 const std::vector<const Item*>& items) {
  Boards b;
  Table status{"run_status",
               "Run status, parse strategies, tokens and cost",
               {"Config", "Served model", "Items", "OK", "Parse error", "Truncated", "API error",
                "Setup error", "Skipped", "Missing", "Strict", "Fenced", "Balanced", "Partial",
                "Prose", "Fallback share", "Prompt tok. (all answers)",
                "Completion tok. (all answers)", "Cost (USD, all answers)"},
               {},
               "Tokens and cost cover every answer in the table, from the server or the cache, "
               "whenever it was asked; cost is the price table's list price (cached prompt "
               "tokens at its cached rate; a batch answer at the batch price), empty when the "
               "served model has no price. "
               "What an invocation was billed is in its last output line. Served model: the "
               "`model` the server answered with. Fallback share = answers that were not the "
               "strict JSON document, over parsed answers. Truncated answers (cut at "
               "--max-tokens) are scored on their complete entries."};
  std::vector<SampleRow> sample_rows;
  for (const std::string& id : config_ids) {
    const int samples = std::max(1, results.samples(id));
    std::map<Status, int> count;
    std::map<std::string, int> strategy;
    int missing = 0;
    long prompt = 0, completion = 0;
    double cost = 0;
    bool priced = false;
    std::set<std::string> served;
    // Every sample's line (run --samples): the counts, tokens and cost of all answers.
    for (int sample = 0; sample < samples; ++sample)
      for (const Item* item : items) {
        const ResultLine* result = results.find(id, item->id(), sample);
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
    if (is_tree_config(results, id)) {
      // A tree config is scored by the tree table, not by the connection metrics.
    } else if (samples > 1) {  // the mean over samples, then its majority vote and best-of-N
      const SampledScores s =
          score_samples(id, items, config_sample_predictions(results, id, items));
      sample_rows.push_back(sample_row(s, BootstrapOptions{}));
      for (const Scoreboard* board : {&s.mean, &s.majority, &s.best}) b.methods.push_back(*board);
    } else {
      Scoreboard board = score_method(id, items, config_predictions(results, id, items));
      (is_predictor(id) ? b.floors : b.methods).push_back(std::move(board));
    }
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
         std::to_string(items.size() * static_cast<std::size_t>(samples)), num(Status::kOk),
         num(Status::kParseError), num(Status::kTruncated), num(Status::kApiError),
         num(Status::kSetupError), num(Status::kSkipped), std::to_string(missing),
         offline ? "-" : by("strict"), offline ? "-" : by("fenced"), offline ? "-" : by("balanced"),
         offline ? "-" : by("partial"), offline ? "-" : by("prose"),
         offline || parsed == 0 ? "-" : percent1(static_cast<double>(fallback) / parsed),
         offline ? "-" : std::to_string(prompt), offline ? "-" : std::to_string(completion),
         offline || !priced ? "-" : fmt_cost(cost)});
  }
  b.extra.push_back(std::move(status));
  if (auto t = samples_table(sample_rows)) b.extra.push_back(std::move(*t));
  b.trees = scored_run_tree_rows(results, config_ids, items);
  if (!b.trees.empty()) {
    std::vector<Table> t = tree_tables(b.trees, BootstrapOptions{});
    b.extra.insert(b.extra.begin(), t.begin(), t.end());
  }
  return b;
}

// The connection tables, unless the run holds nothing but tree configs.
std::vector<Table> connection_tables(const Boards& b) {
  if (b.methods.empty() && b.floors.empty() && !b.trees.empty()) return {};
  return results_tables(b.methods, b.floors);
}

}  // namespace

std::string results_tables_markdown(const ResultsFile& results,
                                    const std::vector<std::string>& config_ids,
                                    const std::vector<const Item*>& items) {
  Boards b = score_all(results, config_ids, items);
  std::vector<Table> tables = connection_tables(b);
  tables.insert(tables.end(), b.extra.begin(), b.extra.end());
  return render_tables(tables, TableFormat::kMarkdown);
}

void write_tables(const fs::path& out_dir, const ResultsFile& results,
                  const std::vector<std::string>& config_ids, const std::vector<const Item*>& items,
                  const std::vector<std::string>& missing_shards) {
  Boards b = score_all(results, config_ids, items);
  std::vector<Table> tables = connection_tables(b);
  tables.insert(tables.end(), b.extra.begin(), b.extra.end());
  write_file_atomic(out_dir / "tables.md", render_tables(tables, TableFormat::kMarkdown));
  write_file_atomic(out_dir / "tables.csv", render_tables(tables, TableFormat::kCsv));
  std::vector<Scoreboard> all = b.methods;
  all.insert(all.end(), b.floors.begin(), b.floors.end());
  json summary = scoreboards_json(all);
  // The tree configs' metrics (with the tree floors), as `rar-eval trees` writes them.
  if (!b.trees.empty()) summary["trees"] = tree_report_json(b.trees, BootstrapOptions{});
  summary["results_version"] = kResultsFormatVersion;
  if (!missing_shards.empty()) summary["missing_shards"] = missing_shards;  // merge --allow-partial
  write_file_atomic(out_dir / "summary.json", summary.dump(2) + "\n");
}

namespace {

// The --shard a run line was run with, from its recorded settings ({"index", "count"}, or
// the "i/n" text of files written before settings were typed); none when unsharded.
std::optional<std::pair<int, int>> shard_of(const RunRecord& run) {
  auto it = run.config.find("shard");
  if (it == run.config.end() || it->is_null()) return std::nullopt;
  if (it->is_object() && it->contains("index") && it->contains("count") &&
      (*it)["index"].is_number_integer() && (*it)["count"].is_number_integer())
    return std::make_pair((*it)["index"].get<int>(), (*it)["count"].get<int>());
  if (it->is_string() && !it->get<std::string>().empty()) return parse_shard(*it);
  return std::nullopt;
}

std::string shard_name(std::pair<int, int> s) { return fmt::format("{}/{}", s.first, s.second); }

// The items a shard of `run`'s selection holds: run_items over its recorded --items (a
// list, or the comma text of older files) and --limit.
std::vector<const Item*> shard_selection(const RunRecord& run, const Dataset& dataset,
                                         std::pair<int, int> shard) {
  std::vector<std::string> ids;
  if (auto it = run.config.find("items"); it != run.config.end()) {
    if (it->is_string()) ids = {it->get<std::string>()};
    if (it->is_array())
      for (const json& v : *it)
        if (v.is_string()) ids.push_back(v.get<std::string>());
  }
  const json limit = run.config.value("limit", json(0));
  return run_items(dataset, ids, limit.is_number_integer() ? limit.get<long>() : 0, shard.first,
                   shard.second);
}

}  // namespace

MergeShards check_shards(const std::vector<std::pair<fs::path, ResultsFile>>& inputs) {
  MergeShards out;
  std::map<int, fs::path> by_index;
  std::optional<fs::path> unsharded;
  for (const auto& [file, results] : inputs) {
    // One shard's file has one spec (in each run line of its resumes); a merged file holds
    // several.
    std::set<std::pair<int, int>> specs;
    for (const RunRecord& run : results.runs)
      if (const auto s = shard_of(run)) {
        specs.insert(*s);
        if (!out.template_run) out.template_run = run;
      }
    if (specs.empty()) {
      unsharded = file;
      continue;
    }
    for (const auto& spec : specs) {
      if (out.count != 0 && out.count != spec.second)
        throw std::invalid_argument(fmt::format(
            "merge: {} is shard {}, but {} is a shard of {}: shards of different splits",
            file.string(), shard_name(spec), by_index.begin()->second.string(), out.count));
      out.count = spec.second;
      if (auto it = by_index.find(spec.first); it != by_index.end() && it->second != file)
        throw std::invalid_argument(fmt::format("merge: shard {} is given twice: {} and {}",
                                                shard_name(spec), it->second.string(),
                                                file.string()));
      by_index[spec.first] = file;
    }
  }
  if (out.count == 0) return out;  // no shards: results of any runs, joined as they are
  if (unsharded)
    throw std::invalid_argument(fmt::format(
        "merge: {} was not run with --shard, but {} is shard {}/{}", unsharded->string(),
        by_index.begin()->second.string(), by_index.begin()->first, out.count));
  for (int i = 0; i < out.count; ++i)
    if (!by_index.count(i)) out.missing.push_back(i);
  return out;
}

int merge_results(const std::vector<fs::path>& inputs, const fs::path& out_dir,
                  const Dataset& dataset, bool allow_partial) {
  const DirLock lock(out_dir, "this merge");  // no run or merge writes it meanwhile
  ResultsFile merged;
  std::vector<std::string> config_order;
  // What the files before a run line were asked with: per config (check_resumable), and
  // the legacy fingerprint of run lines that record nothing else.
  std::map<std::string, ConfigSettings> settings;
  std::string legacy;
  std::vector<std::pair<fs::path, ResultsFile>> read;
  for (const fs::path& in : inputs) {
    fs::path file = fs::is_directory(in) ? in / "results.jsonl" : in;
    if (!fs::exists(file)) throw DataError("merge: " + file.string() + " does not exist");
    read.emplace_back(file, read_results(file));
  }
  // A lost shard (a preempted or failed array task) must not pass as a complete run.
  const MergeShards shards = check_shards(read);
  std::vector<std::string> missing_shards;
  for (int i : shards.missing) missing_shards.push_back(shard_name({i, shards.count}));
  if (!missing_shards.empty()) {
    std::string list;
    for (const std::string& m : missing_shards) list += (list.empty() ? "" : ", ") + m;
    if (!allow_partial)
      throw std::invalid_argument(fmt::format(
          "merge: shard{} {} {} missing; merge every shard, or give --allow-partial to write "
          "the tables with their items counted as missing",
          missing_shards.size() > 1 ? "s" : "", list, missing_shards.size() > 1 ? "are" : "is"));
    rar::log::warn(
        "merge: shard{} {} missing (--allow-partial): their items are counted as missing",
        missing_shards.size() > 1 ? "s" : "", list);
  }
  for (const auto& [file, r] : read) {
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
  // The items of missing shards (--allow-partial) are in the tables, as missing.
  std::set<std::string> wanted = present;
  if (shards.template_run)
    for (int i : shards.missing)
      for (const Item* it : shard_selection(*shards.template_run, dataset, {i, shards.count}))
        wanted.insert(it->id());
  for (const Item& item : dataset.items())
    if (wanted.count(item.id())) items.push_back(&item);
  for (const std::string& id : present)
    if (!dataset.find(id)) rar::log::warn("merge: item '{}' is not in the dataset; not scored", id);

  std::string text;
  for (const RunRecord& run : merged.runs)
    text += run.to_json().dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
  for (const RunEndRecord& end : merged.run_ends) text += end.to_json().dump() + "\n";
  int lines = 0;
  for (const std::string& c : config_order)
    for (const Item* item : items)
      for (int sample = 0; sample < std::max(1, merged.samples(c)); ++sample)
        if (const ResultLine* line = merged.find(c, item->id(), sample)) {
          text += line->to_json().dump(-1, ' ', false, json::error_handler_t::replace) + "\n";
          ++lines;
        }
  fs::create_directories(out_dir);
  write_file_atomic(out_dir / "results.jsonl", text);
  write_tables(out_dir, merged, config_order, items, missing_shards);
  return lines;
}

}  // namespace rar
