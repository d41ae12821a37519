// The tree report (`rar-eval trees`) and the equivalence listing (`rar-eval dataset equivalence`).
#include <fmt/format.h>

#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/log.hpp"
#include "rar/predictors.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar {
using nlohmann::json;

const std::vector<std::string>& tree_floor_names() {
  static const std::vector<std::string> names{"flat", "chain", "geometric", "connections"};
  return names;
}

namespace {

std::string floor_label(const std::string& f) {
  if (f == "flat") return "flat (one step)";
  if (f == "chain") return "left-deep chain";
  if (f == "geometric") return "geometric contacts -> tree";
  return "GT connections -> tree";
}

std::string ids(const std::vector<int>& v) {
  std::string s;
  for (int i : v) s += (s.empty() ? "" : ",") + std::to_string(i);
  return "{" + s + "}";
}

}  // namespace

std::vector<ItemEquivalence> derive_equivalences(const std::vector<const Item*>& items,
                                                 const EquivalenceOptions& options) {
  std::vector<ItemEquivalence> out(items.size());
  parallel_for(items.size(), options.workers,
               [&](std::size_t k) { out[k] = derive_equivalence(*items[k], options); });
  return out;
}

std::vector<Table> equivalence_tables(const std::vector<const Item*>& items,
                                      const std::vector<ItemEquivalence>& derived) {
  Table t{"equivalence",
          "Interchangeable parts derived from the meshes",
          {"Item", "Parts", "Complete", "Classes (2+ parts)", "Mirror twins", "Pairs compared",
           "Official field"},
          {},
          ""};
  int with_classes = 0, classes = 0, in_classes = 0, twins = 0, incomplete = 0;
  std::map<std::size_t, int> sizes;
  double tolerance = 0;
  for (std::size_t k = 0; k < items.size(); ++k) {
    const ItemEquivalence& e = derived[k];
    tolerance = e.tolerance;
    std::string cls, tw;
    for (const auto& g : e.classes.groups()) {
      cls += (cls.empty() ? "" : " ") + ids(g);
      ++classes;
      in_classes += static_cast<int>(g.size());
      ++sizes[g.size()];
    }
    for (auto [a, b] : e.classes.mirror_twins)
      tw += (tw.empty() ? "" : " ") + fmt::format("{}~{}", a, b);
    with_classes += !e.classes.groups().empty();
    twins += static_cast<int>(e.classes.mirror_twins.size());
    incomplete += !e.classes.complete;
    std::string official = "-";
    if (!items[k]->geometric_equivalence.empty()) {
      official = official_classes(*items[k]).class_of == e.classes.class_of ? "agrees" : "differs";
    }
    t.rows.push_back({e.item, std::to_string(items[k]->parts_ct), e.classes.complete ? "yes" : "no",
                      cls.empty() ? "-" : cls, tw.empty() ? "-" : tw,
                      std::to_string(e.compared.size()), official});
  }
  std::string size_list;
  for (auto [s, n] : sizes)
    size_list += (size_list.empty() ? "" : ", ") + fmt::format("{} of size {}", n, s);
  t.note = fmt::format(
      "{} items; {} with interchangeable parts: {} classes ({}) holding {} parts; {} mirror-twin "
      "pairs (listed, not merged); {} items incomplete (a mesh missing). Tolerance: symmetric "
      "Hausdorff distance < {} of the pair's bounding-box diagonal.",
      items.size(), with_classes, classes, size_list.empty() ? "none" : size_list, in_classes,
      twins, incomplete, tolerance);
  return {t};
}

TreeReport build_tree_report(const Dataset& dataset, const std::vector<const Item*>& items,
                             const TreeReportOptions& o) {
  for (const auto& f : o.floors)
    if (std::find(tree_floor_names().begin(), tree_floor_names().end(), f) ==
        tree_floor_names().end())
      throw std::invalid_argument(
          fmt::format("unknown tree floor '{}' (flat, chain, geometric, connections)", f));
  TreeReport r;
  for (const auto& [label, dir] : o.published) {
    TreeRow row{label + " (published)", "published", {}, {}};
    row.trees = read_tree_dir(dir, items).trees;
    if (row.trees.empty())
      rar::log::warn("{}: no tree file for any of the {} items", dir.string(), items.size());
    r.rows.push_back(std::move(row));
  }
  for (const auto& f : o.floors) {
    TreeRow row{floor_label(f), f == "connections" ? "reference" : "floor", {}, {}};
    std::map<std::string, Prediction> geometric;
    if (f == "geometric") {
      PredictorOptions po;
      po.cache_dir = o.work_dir;
      po.workers = o.workers;
      geometric = predict_items("geometric", items, dataset, po).predictions;
    }
    for (const Item* item : items) {
      TreeNode t;
      if (f == "flat")
        t = flat_tree(item->parts_ct);
      else if (f == "chain")
        t = left_deep_chain(item->parts_ct);
      else if (f == "geometric")
        t = tree_from_graph(item->parts_ct, geometric[item->id()].edges);
      else
        t = tree_from_graph(item->parts_ct, item->connections);
      row.trees[item->id()] = std::move(t);
    }
    r.rows.push_back(std::move(row));
  }
  // The classes: the official field, else derived from the meshes (cached in the work dir).
  std::vector<const Item*> to_derive;
  for (const Item* item : items) {
    if (!item->geometric_equivalence.empty())
      r.classes[item->id()] = official_classes(*item);
    else if (o.derive_classes)
      to_derive.push_back(item);
    else
      r.classes[item->id()] = identity_classes(item->parts_ct);
  }
  if (!to_derive.empty()) {
    EquivalenceOptions eo = o.equivalence;
    eo.cache_dir = o.work_dir;
    eo.workers = o.workers;
    auto derived = derive_equivalences(to_derive, eo);
    for (auto& e : derived) r.classes[e.item] = e.classes;
  }
  score_tree_rows(r.rows, items, r.classes);
  r.tables = tree_tables(r.rows, o.bootstrap);
  r.json = tree_report_json(r.rows, o.bootstrap);
  for (const Item* item : items) {
    const PartClasses& c = r.classes[item->id()];
    json twins = json::array();
    for (auto [a, b] : c.mirror_twins) twins.push_back({a, b});
    r.json["classes"][item->id()] = {{"class_of", c.class_of},
                                     {"source", c.source},
                                     {"complete", c.complete},
                                     {"mirror_twins", twins}};
  }
  return r;
}

}  // namespace rar
