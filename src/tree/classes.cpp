// Classes of interchangeable parts: identity, the official field, and which the metrics use.
#include <fmt/format.h>

#include <cstdlib>
#include <map>
#include <numeric>

#include "rar/tree.hpp"

namespace rar {

namespace {

int find_root(std::vector<int>& parent, int i) {
  while (parent[i] != i) i = parent[i] = parent[parent[i]];
  return i;
}

// "3" -> 3; -1 for a composite ("0,2,3") or anything that is not a plain integer.
long plain_id(const std::string& s) {
  if (s.empty() || s.find_first_not_of("0123456789") != std::string::npos) return -1;
  return std::strtol(s.c_str(), nullptr, 10);
}

}  // namespace

PartClasses identity_classes(int n) {
  PartClasses c;
  c.class_of.resize(std::max(n, 0));
  std::iota(c.class_of.begin(), c.class_of.end(), 0);
  c.source = "none";
  return c;
}

std::vector<std::vector<int>> PartClasses::groups() const {
  std::map<int, std::vector<int>> by;
  for (int i = 0; i < static_cast<int>(class_of.size()); ++i) by[class_of[i]].push_back(i);
  std::vector<std::vector<int>> out;
  for (auto& [c, m] : by)
    if (m.size() > 1) out.push_back(m);
  return out;
}

PartClasses classes_from_unions(int n, const std::vector<std::pair<int, int>>& unions) {
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  for (auto [a, b] : unions) {
    int ra = find_root(parent, a), rb = find_root(parent, b);
    if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
  }
  PartClasses c = identity_classes(n);
  // The smallest id of each component: roots are always the smallest (min wins each union).
  for (int i = 0; i < n; ++i) c.class_of[i] = find_root(parent, i);
  return c;
}

PartClasses official_classes(const Item& item) {
  if (item.geometric_equivalence.empty()) return identity_classes(item.parts_ct);
  const std::string field = fmt::format("{}: field 'geometric_equivalence_relation'", item.id());
  std::vector<std::pair<int, int>> unions;
  for (const auto& [key, values] : item.geometric_equivalence) {
    const long k = plain_id(key);
    if (k < 0) {
      if (key.find(',') != std::string::npos) continue;  // a sub-assembly relation
      throw DataError(fmt::format("{}: key '{}' is not a part id", field, key));
    }
    if (k >= item.parts_ct)
      throw DataError(fmt::format("{}: key {}: part id outside [0, {})", field, k, item.parts_ct));
    for (const auto& v : values) {
      const long id = plain_id(v);
      if (id < 0) {
        if (v.find(',') != std::string::npos) continue;
        throw DataError(fmt::format("{}.{}: '{}' is not a part id", field, key, v));
      }
      if (id >= item.parts_ct)
        throw DataError(
            fmt::format("{}.{}: part id {} outside [0, {})", field, key, id, item.parts_ct));
      unions.emplace_back(static_cast<int>(k), static_cast<int>(id));
    }
  }
  PartClasses c = classes_from_unions(item.parts_ct, unions);
  c.source = "official";
  return c;
}

PartClasses item_classes(const Item& item, const std::map<std::string, PartClasses>* derived) {
  if (!item.geometric_equivalence.empty()) return official_classes(item);
  if (derived) {
    auto it = derived->find(item.id());
    if (it != derived->end() && static_cast<int>(it->second.class_of.size()) == item.parts_ct)
      return it->second;
  }
  return identity_classes(item.parts_ct);
}

}  // namespace rar
