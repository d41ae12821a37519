// Regression gate: a committed baseline of table cells and a check that no figure of a new
// report fell more than an allowed drop below it, nor, for a deterministic predictor, rose
// more than as much above it.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>

#include "rar/log.hpp"
#include "rar/predictors.hpp"
#include "rar/report.hpp"

namespace rar {
using nlohmann::json;

namespace {

// The report's cells in baseline form, keyed (table, row, column).
std::map<std::tuple<std::string, std::string, std::string>, double> cells_of(const Report& r) {
  std::map<std::tuple<std::string, std::string, std::string>, double> out;
  for (const auto& mr : r.methods) {
    const std::string& m = mr.board.method;
    for (Metric k : all_metrics())
      out[{"main_results", m, metric_key(k)}] = mr.overall.at(k).estimate;
    for (const auto& [g, a] : mr.board.by_bucket) out[{"by_parts", m, g}] = a.f1;
    for (const auto& [g, a] : mr.board.by_category) out[{"by_category", m, g}] = a.f1;
  }
  // The tree task's rows (rar::add_report_tree_tables): every tree metric of every row.
  if (r.trees.is_object() && r.trees.contains("rows"))
    for (const json& row : r.trees["rows"])
      for (const auto& [key, v] : row["overall"].items())
        out[{"tree_results", row["label"].get<std::string>(), key}] = v["value"].get<double>();
  return out;
}

// The rows of the tree table that are deterministic (its floors).
std::set<std::string> tree_floors(const Report& r) {
  std::set<std::string> out;
  if (r.trees.is_object() && r.trees.contains("rows"))
    for (const json& row : r.trees["rows"])
      if (row.value("kind", "") == "floor") out.insert(row["label"].get<std::string>());
  return out;
}

}  // namespace

Baseline baseline_of(const Report& r) {
  Baseline b;
  b.items = r.items;
  for (const auto& [key, v] : cells_of(r)) {
    const auto& [t, row, col] = key;
    b.cells.push_back({t, row, col, v});
  }
  return b;
}

json baseline_json(const Baseline& b) {
  std::string keys;
  for (const MetricSpec& m : metric_table())
    keys += (keys.empty() ? "" : ", ") + std::string(m.key);
  json j = {{"format_version", kReportFormatVersion},
            {"items", b.items},
            {"note",
             "Regression baseline for rar-eval report --baseline: main_results cells are macro "
             "figures (" +
                 keys +
                 "); by_parts and by_category cells are F1 per group; tree_results cells are the "
                 "tree table's macro figures (docs/METRICS.md, \"Assembly trees\")."},
            {"cells", json::array()}};
  for (const auto& c : b.cells)
    j["cells"].push_back(
        {{"table", c.table}, {"row", c.row}, {"column", c.column}, {"value", c.value}});
  return j;
}

Baseline read_baseline(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DataError(fmt::format("{}: cannot open baseline file", path.string()));
  json j;
  try {
    j = json::parse(in);
  } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
    throw DataError(fmt::format("{}: malformed JSON: {}", path.string(), e.what()));
  }
  const std::string f = path.string();
  // A baseline's layout is the same in versions 1 and 2 (2 changed only the tables' JSON).
  if (!j.is_object() || !j.contains("format_version") || !j["format_version"].is_number_integer() ||
      j["format_version"].get<int>() < 1 || j["format_version"].get<int>() > kReportFormatVersion)
    throw DataError(
        fmt::format("{}: field 'format_version': expected 1 to {}", f, kReportFormatVersion));
  if (!j.contains("items") || !j["items"].is_number_integer())
    throw DataError(f + ": field 'items': expected an integer");
  if (!j.contains("cells") || !j["cells"].is_array())
    throw DataError(f + ": field 'cells': expected a list");
  Baseline b;
  b.items = j["items"];
  for (std::size_t i = 0; i < j["cells"].size(); ++i) {
    const json& c = j["cells"][i];
    for (const char* k : {"table", "row", "column"})
      if (!c.is_object() || !c.contains(k) || !c[k].is_string())
        throw DataError(fmt::format("{}: cells[{}].{}: expected a string", f, i, k));
    if (!c.contains("value") || !c["value"].is_number())
      throw DataError(fmt::format("{}: cells[{}].value: expected a number", f, i));
    b.cells.push_back({c["table"], c["row"], c["column"], c["value"]});
  }
  return b;
}

std::string GateFailure::message() const {
  if (cell.table == "report")
    return fmt::format(
        "the baseline covers {} items but this report covers {}; rerun on the "
        "same items or rewrite the baseline",
        cell.value, value);
  if (missing)
    return fmt::format("table '{}', method '{}', {}: missing from this report (baseline {:.4f})",
                       cell.table, cell.row, cell.column, cell.value);
  if (higher_is_better ? value > cell.value : value < cell.value)  // better: deterministic
    return fmt::format(
        "table '{}', method '{}', {}: {:.4f} is {:.4f} {} the baseline {:.4f}, better than a "
        "deterministic predictor can get (allowed change {:.4f} either way): a change to the "
        "scorer, the loader or the predictor; if it is intended, rewrite the baseline "
        "(--write-baseline)",
        cell.table, cell.row, cell.column, value, std::fabs(value - cell.value),
        value > cell.value ? "above" : "below", cell.value, max_drop);
  if (!higher_is_better)  // a metric whose lower is better: a rise is the regression
    return fmt::format(
        "table '{}', method '{}', {}: {:.4f} is {:.4f} above the baseline {:.4f} (lower is "
        "better; allowed rise {:.4f})",
        cell.table, cell.row, cell.column, value, value - cell.value, cell.value, max_drop);
  return fmt::format(
      "table '{}', method '{}', {}: {:.4f} is {:.4f} below the baseline {:.4f} (allowed drop "
      "{:.4f})",
      cell.table, cell.row, cell.column, value, cell.value - value, cell.value, max_drop);
}

std::vector<GateFailure> check_baseline(const Report& r, const Baseline& baseline,
                                        double max_drop) {
  std::vector<GateFailure> failures;
  if (baseline.items != r.items)
    failures.push_back(
        {{"report", "all", "items", double(baseline.items)}, false, double(r.items), max_drop});
  auto cells = cells_of(r);
  // The floors and the offline predictors are deterministic: the same data gives the same
  // figures, so one that moves the good way beyond the allowance is as wrong as a drop (an
  // inflating bug in the scorer or a predictor would otherwise pass).
  std::set<std::string> deterministic;
  const auto& predictors = predictor_names();
  for (const auto& mr : r.methods)
    if (mr.floor || std::find(predictors.begin(), predictors.end(), mr.method) != predictors.end())
      deterministic.insert(mr.board.method);
  const std::set<std::string> tree_deterministic = tree_floors(r);
  for (const auto& c : baseline.cells) {
    auto it = cells.find({c.table, c.row, c.column});
    if (it == cells.end()) {
      failures.push_back({c, true, 0, max_drop});
      continue;
    }
    // The per-group cells are F1; a main_results cell is its metric's.
    const MetricSpec* m = c.table == "main_results" ? find_metric(c.column) : nullptr;
    const bool higher = m ? m->higher_is_better : true;
    // A tiny tolerance so that a figure equal to the baseline up to rounding passes.
    const double v = it->second;
    const bool worse = higher ? v < c.value - max_drop - 1e-9 : v > c.value + max_drop + 1e-9;
    // Every tree metric is higher-is-better; the tree floors are deterministic.
    const bool fixed = c.table == "tree_results" ? tree_deterministic.count(c.row) > 0
                                                 : deterministic.count(c.row) > 0;
    const bool too_good =
        fixed && (higher ? v > c.value + max_drop + 1e-9 : v < c.value - max_drop - 1e-9);
    if (worse || too_good) failures.push_back({c, false, v, max_drop, higher});
  }
  return failures;
}

bool gate_passes(const Report& r, const std::filesystem::path& baseline_file, double max_drop) {
  const Baseline base = read_baseline(baseline_file);
  const auto failures = check_baseline(r, base, max_drop);
  for (const auto& f : failures) rar::log::error("gate: {}", f.message());
  if (!failures.empty()) {
    rar::log::error("gate: FAILED, {} of {} baseline cells ({})", failures.size(),
                    base.cells.size(), baseline_file.string());
    return false;
  }
  rar::log::info("gate: passed, {} baseline cells within {} of {}", base.cells.size(), max_drop,
                 baseline_file.string());
  return true;
}

}  // namespace rar
