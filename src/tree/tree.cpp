// The tree type: JSON, validation, canonical forms, part sets (docs/METRICS.md, "Assembly trees").
#include "rar/tree.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

namespace rar {
using nlohmann::json;

TreeNode tree_from_assembly(const AssemblyNode& node) {
  if (node.is_leaf()) return TreeNode::make_leaf(node.part);
  TreeNode t;
  for (const auto& c : node.children) t.children.push_back(tree_from_assembly(c));
  return t;
}

namespace {

const char* json_kind(const json& j) {
  switch (j.type()) {
    case json::value_t::null:
      return "null";
    case json::value_t::boolean:
      return "a boolean";
    case json::value_t::string:
      return "a string";
    case json::value_t::object:
      return "an object";
    case json::value_t::number_float:
      return "a non-integer number";
    default:
      return "a value";
  }
}

TreeNode from_json_at(const json& j, const std::string& where, const std::string& path, int depth) {
  if (depth > 64) throw DataError(fmt::format("{}: tree{}: nested deeper than 64", where, path));
  if (j.is_number_integer()) return TreeNode::make_leaf(j.get<long>());
  if (j.is_number_unsigned()) return TreeNode::make_leaf(static_cast<long>(j.get<unsigned long>()));
  if (!j.is_array())
    throw DataError(fmt::format("{}: tree{}: expected a part id or a list, got {}", where,
                                path.empty() ? "" : path, json_kind(j)));
  TreeNode t;
  for (std::size_t k = 0; k < j.size(); ++k)
    t.children.push_back(from_json_at(j[k], where, fmt::format("{}[{}]", path, k), depth + 1));
  return t;
}

void leaves(const TreeNode& t, std::vector<long>& out) {
  if (t.leaf) {
    out.push_back(t.part);
    return;
  }
  for (const auto& c : t.children) leaves(c, out);
}

int count_empty(const TreeNode& t) {
  if (t.leaf) return 0;
  int n = t.children.empty() ? 1 : 0;
  for (const auto& c : t.children) n += count_empty(c);
  return n;
}

std::string join_ids(const auto& ids) {
  std::string s;
  for (const auto& id : ids) s += (s.empty() ? "" : ", ") + std::to_string(id);
  return s;
}

std::string canonical(const TreeNode& t, const std::vector<int>* label) {
  if (t.leaf) {
    if (label && t.part >= 0 && t.part < static_cast<long>(label->size()))
      return std::to_string((*label)[t.part]);
    if (label) return "!" + std::to_string(t.part);
    return std::to_string(t.part);
  }
  if (t.children.size() == 1) return canonical(t.children[0], label);
  std::vector<std::string> parts;
  parts.reserve(t.children.size());
  for (const auto& c : t.children) parts.push_back(canonical(c, label));
  std::sort(parts.begin(), parts.end());
  std::string s = "(";
  for (std::size_t k = 0; k < parts.size(); ++k) s += (k ? "," : "") + parts[k];
  return s + ")";
}

// The part set of t; inner nodes' sets appended to out (the root's last).
std::vector<long> collect_sets(const TreeNode& t, std::vector<std::vector<long>>& out) {
  if (t.leaf) return {t.part};
  std::vector<long> mine;
  for (const auto& c : t.children) {
    auto s = collect_sets(c, out);
    mine.insert(mine.end(), s.begin(), s.end());
  }
  std::sort(mine.begin(), mine.end());  // a multiset: a repeated id stays repeated
  out.push_back(mine);
  return mine;
}

}  // namespace

TreeNode tree_from_json(const json& j, const std::string& where) {
  return from_json_at(j, where, "", 0);
}

json tree_to_json(const TreeNode& t) {
  if (t.leaf) return json(t.part);
  json a = json::array();
  for (const auto& c : t.children) a.push_back(tree_to_json(c));
  return a;
}

std::string tree_to_string(const TreeNode& t) { return tree_to_json(t).dump(); }

TreeCheck check_tree(const TreeNode& t, int n) {
  TreeCheck c;
  std::vector<long> ids;
  leaves(t, ids);
  std::vector<int> count(std::max(n, 0), 0);
  std::set<long> outside;
  for (long id : ids) {
    if (id < 0 || id >= n)
      outside.insert(id);
    else
      ++count[id];
  }
  for (int i = 0; i < n; ++i) {
    if (count[i] == 0) c.missing.push_back(i);
    if (count[i] > 1) c.repeated.push_back(i);
  }
  c.out_of_range.assign(outside.begin(), outside.end());
  c.empty_nodes = count_empty(t);
  return c;
}

std::string TreeCheck::describe() const {
  std::vector<std::string> parts;
  if (!missing.empty()) parts.push_back("missing " + join_ids(missing));
  if (!repeated.empty()) parts.push_back("repeated " + join_ids(repeated));
  if (!out_of_range.empty()) parts.push_back("out of range " + join_ids(out_of_range));
  if (empty_nodes > 0) parts.push_back(fmt::format("{} empty sub-assemblies", empty_nodes));
  std::string s;
  for (const auto& p : parts) s += (s.empty() ? "" : "; ") + p;
  return s;
}

TreeNode collapse_single_children(const TreeNode& t) {
  if (t.leaf) return t;
  if (t.children.size() == 1) return collapse_single_children(t.children[0]);
  TreeNode out;
  for (const auto& c : t.children) out.children.push_back(collapse_single_children(c));
  return out;
}

std::string canonical_form(const TreeNode& t) { return canonical(t, nullptr); }
std::string canonical_form(const TreeNode& t, const std::vector<int>& label) {
  return canonical(t, &label);
}

std::vector<std::vector<long>> inner_part_sets(const TreeNode& t, bool with_root) {
  const TreeNode c = collapse_single_children(t);
  std::vector<std::vector<long>> sets;
  if (c.leaf) return sets;
  collect_sets(c, sets);
  if (!with_root) sets.pop_back();  // post-order: the root's set is the last
  std::sort(sets.begin(), sets.end());
  sets.erase(std::unique(sets.begin(), sets.end()), sets.end());
  return sets;
}

}  // namespace rar
