#include "rar/metrics.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "rar/log.hpp"
#include "rar/util.hpp"

namespace rar {
using nlohmann::json;

Prediction validate_prediction(const RawPrediction& raw, int n) {
  Prediction p;
  p.item = raw.item;
  std::set<Edge> seen;
  for (const auto& [a, b] : raw.pairs) {
    if (a < 0 || b < 0 || a >= n || b >= n) {
      ++p.out_of_range;
    } else if (a == b) {
      ++p.self_loops;
    } else if (!seen.insert(make_edge(static_cast<int>(a), static_cast<int>(b))).second) {
      ++p.duplicates;
    }
  }
  p.edges.assign(seen.begin(), seen.end());
  return p;
}

ItemScore score_item(const Item& item, const EdgeSet& predicted) {
  ItemScore s;
  s.item = item.id();
  s.category = item.category;
  s.parts_ct = item.parts_ct;
  // Both sets are sorted and unique: one merge pass counts the intersection.
  std::vector<Edge> common;
  std::set_intersection(predicted.begin(), predicted.end(), item.connections.begin(),
                        item.connections.end(), std::back_inserter(common));
  s.tp = static_cast<long>(common.size());
  s.fp = static_cast<long>(predicted.size()) - s.tp;
  s.fn = static_cast<long>(item.connections.size()) - s.tp;
  s.tn = item.candidate_pairs() - s.tp - s.fp - s.fn;
  s.precision = predicted.empty() ? 0.0 : double(s.tp) / double(s.tp + s.fp);
  s.recall = item.connections.empty() ? 0.0 : double(s.tp) / double(s.tp + s.fn);
  s.f1 = s.precision + s.recall > 0 ? 2 * s.precision * s.recall / (s.precision + s.recall) : 0.0;
  s.exact = predicted == item.connections;
  const double d =
      double(s.tp + s.fp) * double(s.tp + s.fn) * double(s.tn + s.fp) * double(s.tn + s.fn);
  s.mcc = d > 0 ? (double(s.tp) * double(s.tn) - double(s.fp) * double(s.fn)) / std::sqrt(d) : 0.0;
  return s;
}

const std::vector<MetricSpec>& metric_table() {
  static const std::vector<MetricSpec> table{
      {.key = "f1",
       .label = "F1",
       .item_value = [](const ItemScore& s) { return s.f1; },
       .in_paper = true,
       .paired = true},
      {.key = "precision",
       .label = "Prec.",
       .item_value = [](const ItemScore& s) { return s.precision; },
       .in_paper = true},
      {.key = "recall",
       .label = "Recall",
       .item_value = [](const ItemScore& s) { return s.recall; },
       .in_paper = true},
      {.key = "exact",
       .label = "Exact",
       .item_value = [](const ItemScore& s) { return s.exact ? 1.0 : 0.0; },
       .percent = true,
       .binary = true,
       .in_paper = true,
       .paired = true},
      {.key = "mcc",
       .label = "MCC",
       .item_value = [](const ItemScore& s) { return s.mcc; },
       .paired = true},
  };
  return table;
}

const MetricSpec* find_metric(std::string_view key) {
  for (const MetricSpec& m : metric_table())
    if (key == m.key) return &m;
  return nullptr;
}

json item_metrics_json(const ItemScore& s) {
  json j = json::object();
  for (const MetricSpec& m : metric_table())
    j[m.key] = m.binary ? json(m.item_value(s) != 0) : json(m.item_value(s));
  return j;
}

Aggregate aggregate(const std::vector<ItemScore>& scores) {
  Aggregate a;
  a.items = static_cast<int>(scores.size());
  for (const MetricSpec& m : metric_table()) {
    double sum = 0;  // summed in item order, as the fields below: the same figure
    for (const auto& s : scores) sum += m.item_value(s);
    a.macro[m.key] = a.items > 0 ? sum / a.items : 0.0;
  }
  for (const auto& s : scores) {
    a.precision += s.precision;
    a.recall += s.recall;
    a.f1 += s.f1;
    a.mcc += s.mcc;
    a.exact += s.exact ? 1.0 : 0.0;
    a.tp += s.tp;
    a.fp += s.fp;
    a.fn += s.fn;
  }
  if (a.items > 0) {
    for (double* m : {&a.precision, &a.recall, &a.f1, &a.mcc, &a.exact}) *m /= a.items;
  }
  return a;
}

Scoreboard score_method(const std::string& method, const std::vector<const Item*>& items,
                        const std::map<std::string, Prediction>& predictions) {
  Scoreboard b;
  b.method = method;
  std::map<std::string, std::vector<ItemScore>> by_cat, by_bucket;
  for (const Item* item : items) {
    auto it = predictions.find(item->id());
    ItemScore s;
    if (it == predictions.end()) {
      s = score_item(*item, {});
      s.missing = true;
      b.missing_items.push_back(item->id());
    } else {
      s = score_item(*item, it->second.edges);
      b.out_of_range += it->second.out_of_range;
      b.self_loops += it->second.self_loops;
      b.duplicates += it->second.duplicates;
    }
    by_cat[item->category].push_back(s);
    by_bucket[part_bucket(item->parts_ct)].push_back(s);
    b.items.push_back(std::move(s));
  }
  b.overall = aggregate(b.items);
  for (const auto& [k, v] : by_cat) b.by_category[k] = aggregate(v);
  for (const auto& [k, v] : by_bucket) b.by_bucket[k] = aggregate(v);
  return b;
}

namespace {

long get_id(const json& v, const std::string& where) {
  if (!v.is_number_integer())
    throw DataError(fmt::format("{}: expected an integer part id, got {}", where, v.dump()));
  return v.get<long>();
}

RawPrediction parse_line(const json& j, const std::string& where) {
  if (!j.is_object()) throw DataError(where + ": expected an object");
  auto item = j.find("item");
  if (item == j.end() || !item->is_string())
    throw DataError(where + ": field 'item': expected a string \"Category/name\"");
  RawPrediction r;
  r.item = item->get<std::string>();
  r.where = where;
  if (auto c = j.find("config"); c != j.end() && !c->is_null()) {
    if (!c->is_string())
      throw DataError(
          fmt::format("{} ({}): field 'config': expected a string label", where, r.item));
    r.config = c->get<std::string>();
  }
  auto conns = j.find("connections");
  if (conns == j.end() || !conns->is_array())
    throw DataError(fmt::format("{} ({}): field 'connections': expected a list", where, r.item));
  for (std::size_t k = 0; k < conns->size(); ++k) {
    const json& c = (*conns)[k];
    std::string at = fmt::format("{} ({}): connections[{}]", where, r.item, k);
    if (c.is_array() && c.size() == 2) {
      r.pairs.emplace_back(get_id(c[0], at), get_id(c[1], at));
    } else if (c.is_object() && c.contains("part1") && c.contains("part2")) {
      r.pairs.emplace_back(get_id(c["part1"], at + ".part1"), get_id(c["part2"], at + ".part2"));
    } else {
      throw DataError(at + ": expected [i, j] or {\"part1\": i, \"part2\": j}");
    }
  }
  return r;
}

}  // namespace

std::vector<RawPrediction> read_predictions(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DataError(fmt::format("{}: cannot open predictions file", path.string()));
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return parse_predictions(text, path.string());
}

void for_each_jsonl_line(std::string_view text, const std::string& source, MalformedLines policy,
                         const std::function<void(json& line, const std::string& where)>& fn) {
  std::size_t pos = 0, line_no = 0;
  while (pos < text.size()) {
    const std::size_t nl = text.find('\n', pos);
    const bool last_unterminated = nl == std::string_view::npos;
    const std::string_view line =
        text.substr(pos, last_unterminated ? std::string_view::npos : nl - pos);
    pos = last_unterminated ? text.size() : nl + 1;
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    const std::string where = fmt::format("{}:{}", source, line_no);
    json j;
    try {
      j = json::parse(line);
    } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
      std::string why = e.what();
      if (auto p = why.find("syntax error"); p != std::string::npos) why = why.substr(p);
      // The parser quotes the bytes it stopped at, which may be anything (\xff, ESC).
      why = printable(why);
      if (last_unterminated) {
        rar::log::warn("{}: torn last line (no newline, not JSON; a crash mid-write?) ignored",
                       where);
        break;
      }
      if (policy == MalformedLines::kSkip) {
        rar::log::warn("{}: not JSON (a line torn by an earlier crash?); ignored: {}", where, why);
        continue;
      }
      throw DataError(where + ": malformed JSON line: " + why);
    }
    fn(j, where);
  }
}

std::vector<RawPrediction> parse_predictions(const std::string& text, const std::string& source) {
  std::vector<RawPrediction> out;
  // (config, item) -> (index, where)
  std::map<std::pair<std::string, std::string>, std::pair<std::size_t, std::string>> slot;
  for_each_jsonl_line(text, source, MalformedLines::kTornLastOnly,
                      [&](json& j, const std::string& where) {
                        RawPrediction r = parse_line(j, where);
                        const auto key = std::make_pair(r.config, r.item);
                        if (auto it = slot.find(key); it != slot.end()) {
                          rar::log::warn("{}: {} was already predicted at {}; the later line wins",
                                         where, r.item, it->second.second);
                          out[it->second.first] = std::move(r);
                          it->second.second = where;
                        } else {
                          slot[key] = {out.size(), where};
                          out.push_back(std::move(r));
                        }
                      });
  return out;
}

}  // namespace rar
