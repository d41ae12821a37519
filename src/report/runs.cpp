// Reading runs back for reporting: runner results.jsonl or plain predictions JSONL, grouped
// by config label. Deliberately tolerant of where the runner puts its fields, strict about
// their types, and it never trusts stored metrics (the report rescores the edges).
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <fstream>
#include <set>

#include "rar/predictors.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"

namespace rar {
using nlohmann::json;

namespace {

long part_id(const json& v, const std::string& where) {
  if (!v.is_number_integer())
    throw DataError(fmt::format("{}: expected an integer part id, got {}", where, v.dump()));
  return v.get<long>();
}

// The first of `keys` present in j, or in j["parsed"] when that is an object.
const json* find_field(const json& j, std::initializer_list<const char*> keys, std::string* name) {
  for (const json* scope :
       {&j, j.contains("parsed") && j["parsed"].is_object() ? &j["parsed"] : nullptr}) {
    if (!scope) continue;
    for (const char* k : keys)
      if (auto it = scope->find(k); it != scope->end() && !it->is_null()) {
        *name = scope == &j ? k : std::string("parsed.") + k;
        return &*it;
      }
  }
  return nullptr;
}

std::vector<std::pair<long, long>> read_pairs(const json& list, const std::string& where) {
  if (!list.is_array()) throw DataError(where + ": expected a list of pairs");
  std::vector<std::pair<long, long>> pairs;
  for (std::size_t k = 0; k < list.size(); ++k) {
    const json& c = list[k];
    std::string at = fmt::format("{}[{}]", where, k);
    if (c.is_array() && c.size() == 2)
      pairs.emplace_back(part_id(c[0], at), part_id(c[1], at));
    else if (c.is_object() && c.contains("part1") && c.contains("part2"))
      pairs.emplace_back(part_id(c["part1"], at + ".part1"), part_id(c["part2"], at + ".part2"));
    else
      throw DataError(at + ": expected [i, j] or {\"part1\": i, \"part2\": j}");
  }
  return pairs;
}

// A field at top level or inside a "config" object.
const json* config_field(const json& j, const char* key) {
  if (auto it = j.find(key); it != j.end() && !it->is_null()) return &*it;
  if (auto c = j.find("config"); c != j.end() && c->is_object())
    if (auto it = c->find(key); it != c->end() && !it->is_null()) return &*it;
  return nullptr;
}

struct Line {
  std::string config, method, retrieval, item;
  int k = 0;
  bool ok = true;
  // Scored on its edges: ok lines, and truncated ones (an answer cut at the token limit,
  // scored on the complete entries it held; still counted as failed).
  bool scored = true;
  std::vector<std::pair<long, long>> pairs;
};

Line parse_results_line(const json& j, const std::string& where, const std::string& stem) {
  if (!j.is_object()) throw DataError(where + ": expected a JSON object");
  Line l;
  auto item = j.find("item");
  if (item == j.end() || !item->is_string())
    throw DataError(where + ": field 'item': expected a string \"Category/name\"");
  l.item = item->get<std::string>();
  const std::string at = fmt::format("{} ({})", where, l.item);
  const bool results_line = j.contains("status") || j.contains("method") || j.contains("config");
  if (!results_line) {
    l.config = l.method = stem;
  } else {
    if (const json* m = config_field(j, "method")) {
      if (!m->is_string()) throw DataError(at + ": field 'method': expected a string");
      l.method = m->get<std::string>();
    }
    if (const json* k = config_field(j, "k")) {
      if (!k->is_number_integer() || k->get<long>() < 0)
        throw DataError(at + ": field 'k': expected a non-negative integer");
      l.k = k->get<int>();
    }
    if (const json* r = config_field(j, "retrieval")) {
      if (!r->is_string()) throw DataError(at + ": field 'retrieval': expected a string");
      l.retrieval = r->get<std::string>();
    }
    if (auto c = j.find("config"); c != j.end() && c->is_string()) {
      l.config = c->get<std::string>();
    } else if (!l.method.empty()) {
      l.config = l.method;
      if (l.k > 0) l.config += fmt::format(" k={}", l.k);
      if (!l.retrieval.empty()) l.config += " " + l.retrieval;
    } else {
      throw DataError(at + ": no config label: expected a string 'config' or a 'method'");
    }
    if (l.method.empty()) l.method = l.config;
    if (auto s = j.find("status"); s != j.end()) {
      if (!s->is_string()) throw DataError(at + ": field 'status': expected a string");
      l.ok = s->get<std::string>() == "ok";
      l.scored = l.ok || s->get<std::string>() == "truncated";
    }
  }
  if (!l.scored) return l;  // scored as an empty prediction whatever it holds
  std::string field;
  const json* edges = find_field(j, {"connections", "edges", "predicted"}, &field);
  if (!edges)
    throw DataError(at +
                    ": status ok or truncated but no 'connections', 'edges' or 'predicted' field");
  l.pairs = read_pairs(*edges, at + ": field '" + field + "'");
  return l;
}

// A run's results.jsonl, through the one results reader (rar/results.hpp): the line that
// counts per (config, item) is the one the run's own tables count.
std::vector<Run> read_runner_results(const std::filesystem::path& file, const Dataset& ds,
                                     const std::string& stem) {
  const ResultsFile results = read_results(file);
  std::vector<Run> runs;
  for (const std::string& config : results.configs) {
    Run run{config, "", 0, "", stem};
    for (const auto& [key, line] : results.lines) {
      if (key.first != config) continue;
      run.method = line.method, run.k = line.k, run.retrieval = line.retrieval;
      const Item* item = ds.find(line.item);
      if (!item) {
        run.unknown_items.push_back(line.item);
        continue;
      }
      RawPrediction raw{line.item, {}};
      for (const Edge& e : line.edges) raw.pairs.emplace_back(e.first, e.second);
      run.predictions[line.item] = validate_prediction(raw, item->parts_ct);
      if (line.status != "ok") run.failed_items.push_back(line.item);
    }
    if (!run.unknown_items.empty())
      spdlog::warn("{}: {}: {} items not in the dataset ignored (first: {})", file.string(),
                   run.config, run.unknown_items.size(), run.unknown_items.front());
    runs.push_back(std::move(run));
  }
  return runs;
}

std::vector<Run> read_runs_file(const std::filesystem::path& file, const Dataset& ds) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw DataError(fmt::format("{}: cannot open results file", file.string()));
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  // A directory run (DIR/results.jsonl) is named after DIR (also when given as "."), any
  // other file after its stem: the label of plain predictions and the source of every run.
  std::string stem = file.filename() == "results.jsonl"
                         ? std::filesystem::weakly_canonical(std::filesystem::absolute(file))
                               .parent_path()
                               .filename()
                               .string()
                         : file.stem().string();
  if (is_results_file(file)) return read_runner_results(file, ds, stem);
  std::vector<Run> runs;
  std::map<std::string, std::size_t> slot;
  std::map<std::string, std::set<std::string>> failed, unknown;
  // The runner's own results files are appended to after crashes (kSkip); other files
  // are written by people or scripts and must be well-formed (kTornLastOnly).
  const MalformedLines policy =
      file.filename() == "results.jsonl" ? MalformedLines::kSkip : MalformedLines::kTornLastOnly;
  for_each_jsonl_line(text, file.string(), policy, [&](json& j, const std::string& where) {
    // The runner's results files open each invocation with a {"type": "run"} header line.
    if (j.is_object() && j.contains("type") && j["type"] != "item") return;
    Line l = parse_results_line(j, where, stem);
    auto [it, fresh] = slot.try_emplace(l.config, runs.size());
    if (fresh) runs.push_back(Run{l.config, l.method, l.k, l.retrieval, stem});
    Run& run = runs[it->second];
    const Item* item = ds.find(l.item);
    if (!item) {
      unknown[l.config].insert(l.item);
      return;
    }
    RawPrediction raw{l.item, std::move(l.pairs)};
    run.predictions[l.item] = validate_prediction(raw, item->parts_ct);
    if (l.ok)
      failed[l.config].erase(l.item);  // a resumed run retried it
    else
      failed[l.config].insert(l.item);
  });
  for (auto& run : runs) {
    run.failed_items.assign(failed[run.config].begin(), failed[run.config].end());
    run.unknown_items.assign(unknown[run.config].begin(), unknown[run.config].end());
    if (!run.unknown_items.empty())
      spdlog::warn("{}: {}: {} items not in the dataset ignored (first: {})", file.string(),
                   run.config, run.unknown_items.size(), run.unknown_items.front());
  }
  return runs;
}

}  // namespace

std::vector<Run> read_runs(const std::filesystem::path& path, const Dataset& dataset) {
  namespace fs = std::filesystem;
  const bool dir = fs::is_directory(path);
  const fs::path file = dir ? path / "results.jsonl" : path;
  if (dir && !fs::exists(file))
    throw DataError(fmt::format("{}: no results.jsonl in this directory", path.string()));
  if (!fs::exists(path))
    throw DataError(fmt::format("{}: no such file or directory", path.string()));
  std::vector<Run> runs = read_runs_file(file, dataset);
  // A report of nothing but the floors is not what was asked for (and `view` refuses the
  // same input): an empty run is an error that says so.
  if (runs.empty()) throw DataError(empty_results_message(path));
  return runs;
}

std::string empty_results_message(const std::filesystem::path& path) {
  return fmt::format(
      "{}: no item lines: the results {} is empty (nothing has been run into it yet, or no "
      "line of it could be read)",
      path.string(), std::filesystem::is_directory(path) ? "dir" : "file");
}

std::vector<Run> read_all_runs(const std::vector<std::filesystem::path>& paths,
                               const Dataset& dataset) {
  std::vector<Run> runs;
  std::set<std::string> labels;
  for (std::size_t i = 0; i < paths.size(); ++i)
    for (auto& run : read_runs(paths[i], dataset)) {
      const std::string config = run.config;
      if (i > 0 && config != run.source) run.config = fmt::format("{} [{}]", config, run.source);
      if (labels.count(run.config)) run.config = fmt::format("{} [{}]", config, paths[i].string());
      if (labels.count(run.config)) run.config += fmt::format(" #{}", i + 1);
      labels.insert(run.config);
      runs.push_back(std::move(run));
    }
  return runs;
}

Run predictor_run(const std::string& name, const Dataset& dataset,
                  const std::vector<const Item*>& items, const PredictorOptions& options) {
  Run run{name, name};
  run.source = name;
  run.predictions = predict_items(name, items, dataset, options);
  return run;
}

}  // namespace rar
