// A plan built from an assembly tree (`sim --results` of a tree run): its joins children
// before parents, the parts in the order the joins place them, each part attached to the
// sub-assemblies its join joins, and which joins are valid.
#include <fmt/format.h>

#include <algorithm>
#include <functional>
#include <map>

#include "rar/sim.hpp"
#include "rar/tree.hpp"

namespace rar::sim {

namespace {

std::string ids_text(const std::vector<long>& ids) {
  std::string s;
  for (long id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

struct Builder {
  const Item& item;
  Plan plan;
  std::vector<bool> placed;

  explicit Builder(const Item& it) : item(it), placed(it.parts_ct, false) {}

  // Builds the joins under `t` (children first) and returns the parts of `t` that were
  // placed, in placement order (its sub-assembly), and whether every join under it and its
  // own was valid.
  std::pair<std::vector<int>, bool> build(const TreeNode& t) {
    if (t.leaf) return {{}, true};  // a leaf is placed by its parent's join
    TreeStep step;
    std::vector<std::vector<int>> members;  // each member's placed parts
    std::vector<std::string> problems;
    for (const TreeNode& c : t.children) {
      if (!c.leaf) {
        auto [parts, ok] = build(c);
        if (!ok)
          problems.push_back(fmt::format("a sub-assembly it joins ({}) is not valid",
                                         ids_text({parts.begin(), parts.end()})));
        if (!parts.empty()) members.push_back(std::move(parts));
      }
    }
    for (const TreeNode& c : t.children) {
      if (!c.leaf) continue;
      if (c.part < 0 || c.part >= item.parts_ct) {
        problems.push_back(fmt::format("part {} is not a part of the item", c.part));
      } else if (placed[c.part]) {
        problems.push_back(
            fmt::format("part {} is already placed in another sub-assembly", c.part));
      } else {
        placed[c.part] = true;
        step.places.push_back(static_cast<int>(c.part));
        members.push_back({static_cast<int>(c.part)});
      }
    }
    if (t.children.empty()) problems.push_back("it joins nothing");
    // Its parts, and the attachment: every member's first part to the first member's.
    std::vector<int> all;
    for (const auto& m : members) {
      all.insert(all.end(), m.begin(), m.end());
      if (&m != &members.front()) {
        const int a = std::min(members.front().front(), m.front());
        const int b = std::max(members.front().front(), m.front());
        plan.connections.push_back({a, b});
      }
    }
    step.joins.assign(all.begin(), all.end());
    std::sort(step.joins.begin(), step.joins.end());
    step.valid = problems.empty();
    for (const std::string& p : problems) step.why += (step.why.empty() ? "" : "; ") + p;
    for (int p : step.places) plan.order.push_back(p);
    plan.tree_steps.push_back(std::move(step));
    return {all, plan.tree_steps.back().valid};
  }
};

}  // namespace

Plan plan_from_tree(const Item& item, const TreeNode& tree, std::string source) {
  Builder b(item);
  const TreeNode t = collapse_single_children(tree);
  if (t.leaf) {  // a tree of one part: one join placing it
    TreeNode root;
    root.children.push_back(t);
    b.build(root);
  } else {
    b.build(t);
  }
  Plan plan = std::move(b.plan);
  std::sort(plan.connections.begin(), plan.connections.end());
  plan.connections.erase(std::unique(plan.connections.begin(), plan.connections.end()),
                         plan.connections.end());
  plan.source = std::move(source);
  return plan;
}

std::function<std::string(int, const std::vector<int>&)> tree_validity(const Plan& plan) {
  std::map<int, std::pair<bool, std::string>> by_part;  // part -> its join's verdict
  for (std::size_t i = 0; i < plan.tree_steps.size(); ++i)
    for (int p : plan.tree_steps[i].places)
      by_part[p] = {plan.tree_steps[i].valid,
                    fmt::format("join {} of the tree ({}): {}", i + 1,
                                ids_text(plan.tree_steps[i].joins), plan.tree_steps[i].why)};
  return [by_part](int part, const std::vector<int>&) -> std::string {
    auto it = by_part.find(part);
    if (it == by_part.end()) return fmt::format("part {} is in no join of the tree", part);
    return it->second.first ? "" : it->second.second;
  };
}

}  // namespace rar::sim
