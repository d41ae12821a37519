// The tree table: rows scored over items, macro means with bootstrap intervals, by bucket.
#include <fmt/format.h>

#include <nlohmann/json.hpp>

#include "rar/tree.hpp"

namespace rar {
using nlohmann::json;

namespace {

std::string format_value(const TreeMetricSpec& m, double x) {
  return m.percent ? fmt::format("{:.1f}%", 100 * x) : fmt::format("{:.3f}", x);
}

TableCell with_interval(const TreeMetricSpec& m, const Interval& i) {
  return TableCell::interval(i.estimate, i.low, i.high,
                             fmt::format("{} [{}, {}]", format_value(m, i.estimate),
                                         format_value(m, i.low), format_value(m, i.high)));
}

std::vector<double> values(const std::vector<const TreeScore*>& scores, const TreeMetricSpec& m) {
  std::vector<double> v;
  v.reserve(scores.size());
  for (const TreeScore* s : scores) v.push_back(m.item_value(*s));
  return v;
}

std::vector<const TreeScore*> all_of(const TreeRow& row) {
  std::vector<const TreeScore*> v;
  for (const auto& s : row.scores) v.push_back(&s);
  return v;
}

using Bucketer = std::string (*)(int);

std::map<std::string, std::vector<const TreeScore*>> by_bucket(const TreeRow& row, Bucketer b) {
  std::map<std::string, std::vector<const TreeScore*>> out;
  for (const auto& s : row.scores) out[b(s.parts_ct)].push_back(&s);
  return out;
}

std::string paper_bucket(int n) { return part_bucket(n); }

struct Scheme {
  const char* id;
  const char* title;
  Bucketer bucket;
  const std::vector<std::string>& names;
};

std::vector<Scheme> schemes() {
  return {{"paper", "the paper's part-count buckets", paper_bucket, part_bucket_names()},
          {"manual2skill", "Manual2Skill's part-count buckets", manual2skill_bucket,
           manual2skill_bucket_names()}};
}

std::string note(const BootstrapOptions& o) {
  return fmt::format(
      "Macro means over items; [a, b]: {:.0f}% percentile-bootstrap interval over items ({} "
      "resamples, seed {}).",
      100 * o.level, o.resamples, o.seed);
}

json interval_json(const Interval& i) {
  return {{"value", i.estimate}, {"low", i.low}, {"high", i.high}};
}

}  // namespace

void score_tree_rows(std::vector<TreeRow>& rows, const std::vector<const Item*>& items,
                     const std::map<std::string, PartClasses>& classes) {
  for (TreeRow& row : rows) {
    row.scores.clear();
    for (const Item* item : items) {
      auto it = row.trees.find(item->id());
      row.scores.push_back(score_tree(*item, it == row.trees.end() ? nullptr : &it->second,
                                      item_classes(*item, &classes)));
    }
  }
}

std::vector<Table> tree_tables(const std::vector<TreeRow>& rows, const BootstrapOptions& o) {
  std::vector<Table> tables;
  Table main{"tree_results", "Assembly trees", {"Row", "Kind", "Items", "Missing"}, {}, note(o)};
  for (const auto& m : tree_metric_table()) main.columns.push_back(m.label);
  for (const TreeRow& row : rows) {
    int missing = 0;
    for (const auto& s : row.scores) missing += s.missing;
    TableRow r{row.label, row.kind, TableCell::count(long(row.scores.size())),
               TableCell::count(missing)};
    for (const auto& m : tree_metric_table())
      r.push_back(with_interval(m, bootstrap_mean(values(all_of(row), m), o)));
    main.rows.push_back(std::move(r));
  }
  tables.push_back(std::move(main));
  // Paired tests: the first row against each other one, on the items both were scored on
  // (every row is scored on the same items), for the paired metrics of the table.
  if (rows.size() > 1) {
    Table t{"tree_paired",
            fmt::format("Paired tests: {} against each other row", rows[0].label),
            {"Row"},
            {},
            "Mean difference (first row minus this one) [paired-bootstrap 95% interval] and the "
            "sign-flip permutation p-value, as for connections."};
    for (const auto& m : tree_metric_table())
      if (m.paired) t.columns.push_back(m.label);
    for (std::size_t k = 1; k < rows.size(); ++k) {
      TableRow r{rows[k].label};
      for (const auto& m : tree_metric_table()) {
        if (!m.paired) continue;
        const PairedTest pt =
            paired_test(values(all_of(rows[0]), m), values(all_of(rows[k]), m), o);
        const Interval& d = pt.difference;
        r.push_back(TableCell::interval(
            d.estimate, d.low, d.high,
            m.percent ? fmt::format("{:+.1f}% [{:+.1f}%, {:+.1f}%] p={:.3f}", 100 * d.estimate,
                                    100 * d.low, 100 * d.high, pt.p_value)
                      : fmt::format("{:+.3f} [{:+.3f}, {:+.3f}] p={:.3f}", d.estimate, d.low,
                                    d.high, pt.p_value)));
      }
      t.rows.push_back(std::move(r));
    }
    tables.push_back(std::move(t));
  }
  for (const char* key : {"subassembly_f1", "exact_classes"}) {
    const TreeMetricSpec& m = *find_tree_metric(key);
    for (const Scheme& sc : schemes()) {
      Table t{fmt::format("tree_{}_by_{}", key, sc.id),
              fmt::format("{} by {}", m.label, sc.title),
              {"Row"},
              {},
              note(o)};
      std::map<std::string, int> counts;
      if (!rows.empty())
        for (const auto& s : rows.front().scores) ++counts[sc.bucket(s.parts_ct)];
      for (const auto& b : sc.names) t.columns.push_back(fmt::format("{} (n={})", b, counts[b]));
      for (const TreeRow& row : rows) {
        auto groups = by_bucket(row, sc.bucket);
        TableRow r{row.label};
        for (const auto& b : sc.names) {
          auto g = groups.find(b);
          r.push_back(g == groups.end()
                          ? TableCell::none()
                          : with_interval(m, bootstrap_mean(values(g->second, m), o)));
        }
        t.rows.push_back(std::move(r));
      }
      tables.push_back(std::move(t));
    }
  }
  return tables;
}

json tree_report_json(const std::vector<TreeRow>& rows, const BootstrapOptions& o) {
  json doc = {{"bootstrap", {{"resamples", o.resamples}, {"seed", o.seed}, {"level", o.level}}},
              {"rows", json::array()}};
  for (const TreeRow& row : rows) {
    json r = {{"label", row.label},
              {"kind", row.kind},
              {"overall", json::object()},
              {"by_bucket", json::object()},
              {"items", json::array()}};
    for (const auto& m : tree_metric_table())
      r["overall"][m.key] = interval_json(bootstrap_mean(values(all_of(row), m), o));
    for (const Scheme& sc : schemes())
      for (const auto& [b, scores] : by_bucket(row, sc.bucket))
        for (const auto& m : tree_metric_table())
          r["by_bucket"][sc.id][b][m.key] = interval_json(bootstrap_mean(values(scores, m), o));
    for (const auto& s : row.scores) {
      json it = {{"item", s.item},
                 {"parts_ct", s.parts_ct},
                 {"missing", s.missing},
                 {"problems", s.missing ? std::string("no tree") : s.check.describe()},
                 {"metrics", tree_metrics_json(s)},
                 {"subassembly_precision", s.subassembly_precision},
                 {"subassembly_recall", s.subassembly_recall},
                 {"classes_max_proven", s.classes_max_proven}};
      auto t = row.trees.find(s.item);
      if (t != row.trees.end()) it["tree"] = tree_to_json(t->second);
      r["items"].push_back(std::move(it));
    }
    doc["rows"].push_back(std::move(r));
  }
  return doc;
}

}  // namespace rar
