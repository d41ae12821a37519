#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "rar/report.hpp"

namespace rar {
using nlohmann::json;

std::string fmt3(double x) { return fmt::format("{:.3f}", x); }
std::string percent1(double x) { return fmt::format("{:.1f}%", 100.0 * x); }
std::string format_metric(const MetricSpec& m, double x) {
  return m.percent ? percent1(x) : fmt3(x);
}
TableCell metric_cell(const MetricSpec& m, double x) {
  return TableCell::number(x, format_metric(m, x));
}

TableCell share_cell(long x, long of) {
  if (of <= 0) return TableCell::none();
  const double share = double(x) / of;
  return TableCell::number(share, percent1(share));
}

TableCell TableCell::number(double value, std::string text) {
  TableCell c(std::move(text));
  c.kind = Kind::kNumber;
  c.value = value;
  return c;
}
TableCell TableCell::count(long value) {
  TableCell c = number(double(value), std::to_string(value));
  c.kind = Kind::kCount;
  return c;
}
TableCell TableCell::interval(double estimate, double low, double high, std::string text) {
  TableCell c = number(estimate, std::move(text));
  c.kind = Kind::kInterval;
  c.low = low;
  c.high = high;
  return c;
}
TableCell TableCell::none(std::string text) {
  TableCell c(std::move(text));
  c.kind = Kind::kNone;
  return c;
}

TableFormat parse_table_format(const std::string& s) {
  if (s == "md" || s == "markdown") return TableFormat::kMarkdown;
  if (s == "csv") return TableFormat::kCsv;
  if (s == "json") return TableFormat::kJson;
  throw std::invalid_argument("unknown format '" + s + "' (expected md, csv or json)");
}

namespace {

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string markdown(const std::vector<Table>& tables) {
  std::string out;
  for (const auto& t : tables) {
    out += "### " + t.title + "\n\n|";
    for (const auto& c : t.columns) out += " " + c + " |";
    out += "\n|";
    for (std::size_t i = 0; i < t.columns.size(); ++i) out += i == 0 ? " --- |" : " ---: |";
    out += "\n";
    for (const auto& r : t.rows) {
      out += "|";
      for (const auto& c : r) out += " " + c.text + " |";
      out += "\n";
    }
    if (!t.note.empty()) out += "\n" + t.note + "\n";
    out += "\n";
  }
  return out;
}

// One CSV document for many tables: each row is prefixed by its table id, and each table
// starts with its own header row, so `grep ^main_results,` extracts one table.
std::string csv(const std::vector<Table>& tables) {
  std::string out = fmt::format("# rar-eval tables, format_version {}\n", kReportFormatVersion);
  for (const auto& t : tables) {
    out += "table";
    for (const auto& c : t.columns) out += "," + csv_field(c);
    out += "\n";
    for (const auto& r : t.rows) {
      out += csv_field(t.id);
      for (const auto& c : r) out += "," + csv_field(c.text);
      out += "\n";
    }
  }
  return out;
}

json cell_json(const TableCell& c) {
  // A count is an integer in JSON; a figure stays a real even when it is whole (F1 1.0).
  auto number = [](double v) -> json { return std::isfinite(v) ? json(v) : json(nullptr); };
  switch (c.kind) {
    case TableCell::Kind::kText:
      return c.text;
    case TableCell::Kind::kCount:
      return static_cast<long long>(c.value);
    case TableCell::Kind::kNumber:
      return number(c.value);
    case TableCell::Kind::kInterval:
      return {{"estimate", number(c.value)}, {"low", number(c.low)}, {"high", number(c.high)}};
    case TableCell::Kind::kNone:
      return nullptr;
  }
  return nullptr;
}

// Rows as objects keyed by column, each cell as cell_json gives it.
json tables_json(const std::vector<Table>& tables) {
  json j = {{"format_version", kReportFormatVersion}, {"tables", json::array()}};
  for (const auto& t : tables) {
    json rows = json::array();
    for (const auto& r : t.rows) {
      json row = json::object();
      for (std::size_t i = 0; i < t.columns.size() && i < r.size(); ++i)
        row[t.columns[i]] = cell_json(r[i]);
      rows.push_back(row);
    }
    j["tables"].push_back(
        {{"id", t.id}, {"title", t.title}, {"columns", t.columns}, {"rows", rows}});
  }
  return j;
}

struct Stats {
  double mean = 0, sd = 0;
  int min = 0, max = 0;
  long sum = 0;
};

// Sample standard deviation (n - 1), as a reader of a dataset table would expect.
Stats stats(const std::vector<int>& v) {
  Stats s;
  if (v.empty()) return s;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  for (int x : v) s.sum += x;
  s.mean = double(s.sum) / v.size();
  double ss = 0;
  for (int x : v) ss += (x - s.mean) * (x - s.mean);
  s.sd = v.size() > 1 ? std::sqrt(ss / (v.size() - 1)) : 0.0;
  return s;
}

// Categories ordered by item count (descending), then name: Chair first, as in the paper.
std::vector<std::string> categories_by_count(const std::map<std::string, int>& count) {
  std::vector<std::string> cats;
  for (const auto& [k, v] : count) cats.push_back(k);
  std::stable_sort(cats.begin(), cats.end(),
                   [&](const auto& a, const auto& b) { return count.at(a) > count.at(b); });
  return cats;
}

}  // namespace

std::string render_tables(const std::vector<Table>& tables, TableFormat format) {
  switch (format) {
    case TableFormat::kMarkdown:
      return markdown(tables);
    case TableFormat::kCsv:
      return csv(tables);
    case TableFormat::kJson:
      return tables_json(tables).dump(2) + "\n";
  }
  return {};
}

namespace {

TableCell integer(long v) { return TableCell::count(v); }
TableCell real(double v, int decimals) {
  return TableCell::number(v, fmt::format("{:.{}f}", v, decimals));
}
TableCell label(const std::string& s) { return s; }
TableCell empty() { return TableCell::none(""); }

std::vector<Table> dataset_table_list(const Dataset& ds) {
  std::vector<int> parts, conns;
  std::map<std::string, std::vector<const Item*>> by_cat;
  std::map<std::string, int> cat_count, bucket_count;
  int missing_mesh_items = 0, missing_meshes = 0, no_manual = 0, isolated_items = 0;
  long manuals = 0;
  for (const auto& it : ds.items()) {
    parts.push_back(it.parts_ct);
    conns.push_back(static_cast<int>(it.connections.size()));
    by_cat[it.category].push_back(&it);
    ++cat_count[it.category];
    ++bucket_count[part_bucket(it.parts_ct)];
    if (!it.assets.missing_parts.empty()) ++missing_mesh_items;
    missing_meshes += static_cast<int>(it.assets.missing_parts.size());
    manuals += static_cast<long>(it.assets.manuals.size());
    if (it.assets.manuals.empty()) ++no_manual;
    std::vector<int> degree(it.parts_ct, 0);
    for (const auto& [a, b] : it.connections) ++degree[a], ++degree[b];
    if (std::count(degree.begin(), degree.end(), 0) > 0) ++isolated_items;
  }
  Stats p = stats(parts), c = stats(conns);

  Table totals{
      "dataset_totals", "Dataset totals", {"Quantity", "Total", "Mean", "Std", "Min", "Max"}};
  totals.rows.push_back({label("Items"), integer(static_cast<long>(ds.items().size())), empty(),
                         empty(), empty(), empty()});
  totals.rows.push_back({label("Parts"), integer(p.sum), real(p.mean, 2), real(p.sd, 2),
                         integer(p.min), integer(p.max)});
  totals.rows.push_back({label("Connections"), integer(c.sum), real(c.mean, 2), real(c.sd, 2),
                         integer(c.min), integer(c.max)});
  totals.note = "Per-item mean and sample standard deviation (n - 1).";

  Table cats{"dataset_by_category",
             "Dataset statistics by category",
             {"Category", "Count", "Avg Parts", "Avg Connections"}};
  for (const auto& cat : categories_by_count(cat_count)) {
    std::vector<int> cp, cc;
    for (const Item* it : by_cat[cat]) {
      cp.push_back(it->parts_ct);
      cc.push_back(static_cast<int>(it->connections.size()));
    }
    cats.rows.push_back(
        {label(cat), integer(cat_count[cat]), real(stats(cp).mean, 1), real(stats(cc).mean, 1)});
  }

  Table buckets{"dataset_by_parts", "Items by number of parts", {"Parts", "Count"}};
  for (const auto& b : part_bucket_names())
    buckets.rows.push_back({label(b), integer(bucket_count[b])});

  Table assets{"dataset_assets", "Asset coverage", {"Quantity", "Value"}};
  assets.rows.push_back({label("Manual PDFs"), integer(manuals)});
  assets.rows.push_back({label("Items without a manual"), integer(no_manual)});
  assets.rows.push_back({label("Part meshes present"), integer(p.sum - missing_meshes)});
  assets.rows.push_back({label("Part meshes missing"), integer(missing_meshes)});
  assets.rows.push_back({label("Items with a missing mesh"), integer(missing_mesh_items)});
  assets.rows.push_back({label("Items with an unconnected part"), integer(isolated_items)});
  return {totals, cats, buckets, assets};
}

}  // namespace

std::vector<Table> dataset_tables(const Dataset& ds) { return dataset_table_list(ds); }

// The tables as tables_json lays them out (numbers unrounded, empty cells null), and the
// items.
json dataset_stats_json(const Dataset& ds) {
  json j = tables_json(dataset_tables(ds));
  json items = json::array();
  for (const auto& it : ds.items()) {
    items.push_back({{"item", it.id()},
                     {"parts", it.parts_ct},
                     {"connections", it.connections.size()},
                     {"missing_parts", it.assets.missing_parts},
                     {"manuals", it.assets.manuals.size()}});
  }
  j["items"] = items;
  return j;
}

std::vector<Table> results_tables(const std::vector<Scoreboard>& methods,
                                  const std::vector<Scoreboard>& floors) {
  std::vector<const Scoreboard*> all;
  for (const auto& b : methods) all.push_back(&b);
  for (const auto& b : floors) all.push_back(&b);
  std::vector<Table> out;

  Table main{"main_results", "Main results", {"Method"}};
  for (const MetricSpec& m : metric_table()) main.columns.push_back(m.label);
  main.columns.push_back("Items");
  for (const auto* b : all) {
    TableRow row{b->method};
    for (const MetricSpec& m : metric_table())
      row.push_back(metric_cell(m, b->overall.macro.at(m.key)));
    row.push_back(TableCell::count(b->overall.items));
    main.rows.push_back(std::move(row));
  }
  main.note =
      "Macro averages over items. MCC: Matthews correlation over all n(n-1)/2 candidate pairs "
      "(0 = no better than chance; the complete graph scores 0).";
  if (!floors.empty()) {
    std::string names;
    for (const auto& f : floors) names += (names.empty() ? "" : ", ") + f.method;
    main.note += " Floors (no model): " + names + ".";
  }
  out.push_back(main);

  auto per_group = [&](const std::string& id, const std::string& title, const std::string& key,
                       const std::vector<std::string>& groups, auto member) {
    Table t{id, title, {key, "Count"}};
    for (const auto* b : all) t.columns.push_back(b->method + " F1");
    for (const auto& g : groups) {
      TableRow row{g};
      int count = 0;
      for (const auto* b : all) {
        auto it = (b->*member).find(g);
        if (it != (b->*member).end()) count = std::max(count, it->second.items);
      }
      row.push_back(TableCell::count(count));
      for (const auto* b : all) {
        auto it = (b->*member).find(g);
        row.push_back(it == (b->*member).end()
                          ? TableCell::none()
                          : TableCell::number(it->second.f1, fmt3(it->second.f1)));
      }
      t.rows.push_back(row);
    }
    return t;
  };
  out.push_back(per_group("by_parts", "F1 by number of parts", "Parts", part_bucket_names(),
                          &Scoreboard::by_bucket));
  std::map<std::string, int> cat_count;
  if (!all.empty())
    for (const auto& [cat, a] : all.front()->by_category) cat_count[cat] = a.items;
  out.push_back(per_group("by_category", "F1 by category", "Category",
                          categories_by_count(cat_count), &Scoreboard::by_category));

  Table err{"error_analysis",
            "Error analysis (micro totals)",
            {"Method", "Ground truth", "Predicted", "Correct (TP)", "Recall", "Missing (FN)",
             "% of GT", "Extra (FP)", "% of pred."}};
  for (const auto* b : all) {
    const auto& a = b->overall;
    err.rows.push_back({b->method, TableCell::count(a.truth()), TableCell::count(a.predicted()),
                        TableCell::count(a.tp), share_cell(a.tp, a.truth()), TableCell::count(a.fn),
                        share_cell(a.fn, a.truth()), TableCell::count(a.fp),
                        share_cell(a.fp, a.predicted())});
  }
  out.push_back(err);

  bool any_missing = false, any_invalid = false;
  for (const auto* b : all) {
    any_missing |= !b->missing_items.empty();
    any_invalid |= b->out_of_range + b->self_loops + b->duplicates > 0;
  }
  if (any_missing || any_invalid) {
    Table v{"validation",
            "Prediction validation",
            {"Method", "Missing items", "Out-of-range pairs", "Self-loops", "Duplicates"}};
    for (const auto* b : all)
      v.rows.push_back({b->method, TableCell::count(long(b->missing_items.size())),
                        TableCell::count(b->out_of_range), TableCell::count(b->self_loops),
                        TableCell::count(b->duplicates)});
    v.note = "Missing items are scored as empty predictions; invalid pairs are dropped.";
    out.push_back(v);
  }
  return out;
}

json scoreboards_json(const std::vector<Scoreboard>& boards) {
  auto agg = [](const Aggregate& a) {
    json j{{"items", a.items}, {"tp", a.tp}, {"fp", a.fp}, {"fn", a.fn}};
    for (const MetricSpec& m : metric_table()) j[m.key] = a.macro.at(m.key);
    return j;
  };
  json j = {{"format_version", kReportFormatVersion}, {"methods", json::array()}};
  for (const auto& b : boards) {
    json m = {{"method", b.method}, {"overall", agg(b.overall)}};
    for (const auto& [k, a] : b.by_category) m["by_category"][k] = agg(a);
    for (const auto& [k, a] : b.by_bucket) m["by_parts"][k] = agg(a);
    m["missing_items"] = b.missing_items;
    m["invalid"] = {{"out_of_range", b.out_of_range},
                    {"self_loops", b.self_loops},
                    {"duplicates", b.duplicates}};
    json items = json::array();
    for (const auto& s : b.items) {
      json item = item_metrics_json(s);
      item.update({{"item", s.item},
                   {"parts", s.parts_ct},
                   {"tp", s.tp},
                   {"fp", s.fp},
                   {"fn", s.fn},
                   {"missing", s.missing}});
      items.push_back(std::move(item));
    }
    m["items"] = items;
    j["methods"].push_back(m);
  }
  return j;
}

}  // namespace rar
