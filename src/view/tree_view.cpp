// The item page of a tree line: the predicted and the true assembly tree side by side as one
// SVG (templates/view/tree.mustache), each sub-assembly a node over its children, those
// whose part set the other tree has too marked as matched; and the tree metrics.
#include <fmt/format.h>

#include <algorithm>
#include <set>

#include "rar/tree.hpp"
#include "site_context.hpp"

namespace rar::view::detail {

namespace {

constexpr double kLeafGap = 34, kLevelGap = 56, kMargin = 24, kRadius = 13, kSideGap = 60;

struct Laid {
  std::vector<json> nodes, links;
  double width = 0;
  int depth = 0;
};

// The sorted part ids under `t`, as given (a repeated id stays repeated).
std::vector<long> parts_under(const TreeNode& t) {
  if (t.leaf) return {t.part};
  std::vector<long> out;
  for (const TreeNode& c : t.children) {
    std::vector<long> p = parts_under(c);
    out.insert(out.end(), p.begin(), p.end());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string set_label(const std::vector<long>& parts) {
  std::string s = "{";
  for (std::size_t i = 0; i < parts.size(); ++i) s += (i ? "," : "") + std::to_string(parts[i]);
  return s + "}";
}

int depth_of(const TreeNode& t) {
  int d = 0;
  for (const TreeNode& c : t.children) d = std::max(d, 1 + depth_of(c));
  return d;
}

// Lays `t` out: leaves left to right at the bottom row's x positions, an inner node over
// the mean of its children, the root at the top. Returns the node's (x, y).
std::pair<double, double> lay(const TreeNode& t, int level, int depth, double x0, double& next_x,
                              const std::set<std::vector<long>>& other, Laid& out, bool root,
                              const std::string& side) {
  const double y = kMargin + level * kLevelGap;
  if (t.leaf) {
    const double x = x0 + next_x;
    next_x += kLeafGap;
    out.nodes.push_back({{"x", num(x)},
                         {"y", num(y)},
                         {"r", num(kRadius)},
                         {"ty", num(y + 4)},
                         {"label", std::to_string(t.part)},
                         {"kind", "leaf"},
                         {"title", fmt::format("part {}", t.part)}});
    return {x, y};
  }
  std::vector<std::pair<double, double>> kids;
  for (const TreeNode& c : t.children)
    kids.push_back(lay(c, level + 1, depth, x0, next_x, other, out, false, side));
  double x = 0;
  for (const auto& k : kids) x += k.first;
  x = kids.empty() ? x0 + next_x : x / kids.size();
  if (kids.empty()) next_x += kLeafGap;
  for (const auto& k : kids)
    out.links.push_back(
        {{"x1", num(x)}, {"y1", num(y)}, {"x2", num(k.first)}, {"y2", num(k.second)}});
  const std::vector<long> parts = parts_under(t);
  const bool matched = !root && other.count(parts) > 0;
  const std::string kind = root ? "root" : matched ? "matched" : "unmatched";
  out.nodes.push_back({{"x", num(x)},
                       {"y", num(y)},
                       {"r", num(kRadius / 2)},
                       {"ty", num(y - kRadius)},
                       {"label", ""},
                       {"kind", kind},
                       {"title", fmt::format("{} sub-assembly {}: {}", side, set_label(parts),
                                             root      ? "the finished item"
                                             : matched ? "the other tree has it too"
                                                       : "not in the other tree")}});
  (void)depth;
  return {x, y};
}

Laid layout(const TreeNode& t, double x0, const std::set<std::vector<long>>& other,
            const std::string& side) {
  Laid out;
  double next_x = kMargin;
  out.depth = depth_of(t);
  lay(t, 0, out.depth, x0, next_x, other, out, true, side);
  out.width = next_x + kMargin - kLeafGap / 2;
  return out;
}

std::set<std::vector<long>> sets_of(const TreeNode& t) {
  const auto v = inner_part_sets(t, /*with_root=*/false);
  return {v.begin(), v.end()};
}

}  // namespace

json tree_section(const SiteContext& c, const Item& item, const ResultLine& line) {
  const std::optional<TreeNode> predicted = scored_tree(line);
  const TreeNode truth = collapse_single_children(tree_from_assembly(item.assembly_tree));
  const TreeScore s =
      score_tree(item, predicted ? &*predicted : nullptr, item_classes(item, nullptr));
  json facts = json::array();
  for (const TreeMetricSpec& m : tree_metric_table())
    facts.push_back({{"label", m.label},
                     {"value", m.binary    ? std::string(m.item_value(s) != 0 ? "yes" : "no")
                               : m.percent ? fmt::format("{:.1f}%", 100 * m.item_value(s))
                                           : fmt::format("{:.3f}", m.item_value(s))}});
  json model = {{"item", item.id()}, {"facts", facts}};
  model["problems"] = s.missing ? std::string("no tree") : s.check.describe();
  model["has_problems"] = !model["problems"].get<std::string>().empty();
  if (!predicted) {
    model["svg"] = "";
    model["has_svg"] = false;
    return model;
  }
  const TreeNode pred = collapse_single_children(*predicted);
  const auto pred_sets = sets_of(pred), true_sets = sets_of(truth);
  int matched = 0;
  for (const auto& p : pred_sets) matched += true_sets.count(p) > 0;
  Laid left = layout(pred, 0, true_sets, "predicted");
  Laid right = layout(truth, left.width + kSideGap, pred_sets, "true");
  const int depth = std::max(left.depth, right.depth);
  json svg = {{"item", item.id()},
              {"width", num(left.width + kSideGap + right.width)},
              {"height", num(2 * kMargin + depth * kLevelGap + 24)},
              {"label_y", num(2 * kMargin + depth * kLevelGap + 16)},
              {"left_x", num(kMargin)},
              {"right_x", num(left.width + kSideGap + kMargin)},
              {"matched", matched},
              {"predicted_sets", pred_sets.size()},
              {"true_sets", true_sets.size()},
              {"nodes", json::array()},
              {"links", json::array()}};
  for (Laid* l : {&left, &right}) {
    for (json& n : l->nodes) svg["nodes"].push_back(std::move(n));
    for (json& k : l->links) svg["links"].push_back(std::move(k));
  }
  model["svg"] = c.templates.render("tree", svg);
  model["has_svg"] = true;
  return model;
}

}  // namespace rar::view::detail
