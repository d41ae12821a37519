// Tables people read: the paper's dataset statistics and results tables (Tables 1-6),
// rendered as Markdown, CSV or JSON. Rendering is deterministic: the same scoreboards give
// byte-identical output.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/metrics.hpp"

namespace rar {

// Version of every JSON/CSV document this module writes (docs/FORMATS.md).
inline constexpr int kReportFormatVersion = 1;

struct Table {
  std::string id;     // stable key, e.g. "main_results"; CSV rows carry it
  std::string title;  // heading shown to people
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
  std::string note;  // optional line under the table
};

enum class TableFormat { kMarkdown, kCsv, kJson };
TableFormat parse_table_format(
    const std::string& s);  // "md", "csv", "json"; throws invalid_argument

std::string render_tables(const std::vector<Table>& tables, TableFormat format);

// Dataset statistics: totals (items, parts, connections with mean/std/min/max), per category,
// per part-count bucket, asset coverage.
std::vector<Table> dataset_tables(const Dataset& ds);
nlohmann::json dataset_stats_json(const Dataset& ds);

// Results tables shaped like the paper's: main results (F1, P, R, exact, + MCC), F1 by
// part count, F1 by category, error analysis (micro TP/FP/FN). `methods` are shown first,
// then `floors` (trivial predictors), in the order given.
std::vector<Table> results_tables(const std::vector<Scoreboard>& methods,
                                  const std::vector<Scoreboard>& floors);

// Every number of the scoreboards, per item too, with kReportFormatVersion.
nlohmann::json scoreboards_json(const std::vector<Scoreboard>& boards);

// Fixed-precision formatting used by every table.
std::string fmt3(double x);      // 0.537
std::string percent1(double x);  // 0.088 -> "8.8%"

}  // namespace rar
