// The run page: the report's tables, the plots, the paired tests and the item table.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <set>
#include <system_error>

#include "rar/util.hpp"
#include "view/site_context.hpp"

namespace rar::view::detail {

std::string run_page(const SiteContext& c, const RunInput& run, const fs::path& run_dir,
                     const std::vector<std::pair<std::string, std::string>>& plots,
                     const std::map<std::pair<std::string, std::string>, std::string>& compare,
                     const json& cross_run_pairs, const std::string& served) {
  json m;
  m["title"] = run.id;
  m["crumbs"] = json::array({crumb("../../index.html", "runs")});
  m["source"] = run.source;
  m["results_href"] = link(run_dir, run.file);
  m["served_model"] = served;
  m["date"] = run.started.empty() ? "unknown" : run.started;
  m["resamples"] = c.options.resamples;
  std::string floors;
  for (const auto& f : c.options.floors) floors += (floors.empty() ? "" : ", ") + f;
  m["floors"] = floors.empty() ? "none" : floors;

  json tables = json::array();
  for (const Table& t : run.report.tables) {
    json rows = json::array();
    for (const auto& r : t.rows) {
      json cells = json::array();
      for (const TableCell& cell : r) cells.push_back(cell.text);
      rows.push_back({{"cells", cells}});
    }
    json tm{{"id", slug(t.id)}, {"title", t.title}, {"columns", t.columns},
            {"rows", rows},     {"note", t.note},   {"has_note", !t.note.empty()}};
    tables.push_back({{"html", c.templates.render("table", tm)}});
  }
  m["tables"] = tables;
  json pl = json::array();
  for (const auto& [file, caption] : plots)
    pl.push_back({{"file", "plots/" + file}, {"caption", caption}});
  m["plots"] = pl;

  json paired = json::array();
  for (const PairedTest& t : run.report.paired) {
    auto it = compare.find({t.a, t.b});
    paired.push_back(
        {{"a", t.a},
         {"b", t.b},
         {"metric", metric_label(t.metric)},
         {"items", t.items},
         {"mean_a", t.tested() ? num(t.mean_a) : "-"},
         {"mean_b", t.tested() ? num(t.mean_b) : "-"},
         {"difference", t.tested() ? fmt::format("{:+.3f}", t.difference.estimate) : "-"},
         {"low", t.tested() ? fmt::format("{:+.3f}", t.difference.low) : "-"},
         {"high", t.tested() ? fmt::format("{:+.3f}", t.difference.high) : "-"},
         {"p", t.tested() ? fmt::format("{:.4f}", t.p_value) : "-"},
         {"href", it == compare.end() ? json(false) : json("compare/" + it->second)}});
  }
  for (const auto& row : cross_run_pairs) paired.push_back(row);
  m["paired"] = paired;

  std::set<std::string> categories, statuses, buckets_seen, parses;
  json items = json::array();
  for (const auto& [key, line] : run.results.lines) {
    const Item* item = c.dataset.find(line.item);
    if (!item) continue;
    const ItemScore s = score_item(*item, scored_prediction(line, *item).edges);
    const std::string parse = line.answer && !line.answer->parse_strategy.empty()
                                  ? line.answer->parse_strategy
                              : line.offline ? "offline"
                                             : "-";
    const std::string status = to_string(line.status);
    const std::string bucket = part_bucket(item->parts_ct);
    categories.insert(item->category);
    statuses.insert(status);
    buckets_seen.insert(bucket);
    parses.insert(parse);
    items.push_back({{"item", line.item},
                     {"config", line.config},
                     {"category", item->category},
                     {"bucket", bucket},
                     {"parts", item->parts_ct},
                     {"status", status},
                     {"parse", parse},
                     {"f1", num(s.f1)},
                     {"mcc", num(s.mcc)},
                     {"href", "items/" + item_page_name(line.config, line.item)}});
  }
  json buckets = json::array();
  for (const auto& b : part_bucket_names())
    if (buckets_seen.count(b)) buckets.push_back(b);
  m["items"] = items;
  m["item_count"] = items.size();
  m["categories"] = categories;
  m["statuses"] = statuses;
  m["buckets"] = buckets;
  m["parses"] = parses;
  return c.templates.render("run", m);
}

}  // namespace rar::view::detail
