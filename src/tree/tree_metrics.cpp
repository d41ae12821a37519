// The tree metrics, one function each, and their table (docs/METRICS.md, "Assembly trees").
#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "rar/tree.hpp"

namespace rar {
using nlohmann::json;

namespace {

using Set = std::vector<long>;

struct Prf {
  double p = 0, r = 0, f = 0;
};

Prf prf(std::size_t matched_p, std::size_t np, std::size_t matched_t, std::size_t nt) {
  Prf x;
  x.p = np ? double(matched_p) / double(np) : 0.0;
  x.r = nt ? double(matched_t) / double(nt) : 0.0;
  x.f = x.p + x.r > 0 ? 2 * x.p * x.r / (x.p + x.r) : 0.0;
  return x;
}

// Sub-assembly P/R/F1 of predicted sets against true ones (both sorted and unique).
Prf set_prf(const std::vector<Set>& pred, const std::set<Set>& truth) {
  std::size_t inter = 0;
  for (const Set& s : pred) inter += truth.count(s);
  return prf(inter, pred.size(), inter, truth.size());
}

std::vector<Set> relabel(const std::vector<Set>& sets, const std::vector<int>& sigma) {
  std::vector<Set> out;
  out.reserve(sets.size());
  for (const Set& s : sets) {
    Set m;
    m.reserve(s.size());
    for (long id : s) m.push_back(id >= 0 && id < long(sigma.size()) ? sigma[id] : id);
    std::sort(m.begin(), m.end());
    out.push_back(std::move(m));
  }
  return out;
}

// The leaves' root paths: for each occurrence of a part id, the list of inner-node ids from
// the root down to its parent.
void root_paths(const TreeNode& t, std::vector<int>& path, int& next,
                std::map<long, std::vector<std::vector<int>>>& out) {
  if (t.leaf) {
    out[t.part].push_back(path);
    return;
  }
  path.push_back(next++);
  for (const auto& c : t.children) root_paths(c, path, next, out);
  path.pop_back();
}

std::size_t common_prefix(const std::vector<int>& a, const std::vector<int>& b) {
  std::size_t k = 0;
  while (k < a.size() && k < b.size() && a[k] == b[k]) ++k;
  return k;
}

// 0: the three meet at one node; 1: a and b join first; 2: a and c; 3: b and c.
int topology(const std::vector<int>& a, const std::vector<int>& b, const std::vector<int>& c) {
  const std::size_t ab = common_prefix(a, b), ac = common_prefix(a, c), bc = common_prefix(b, c);
  if (ab > ac && ab > bc) return 1;
  if (ac > ab && ac > bc) return 2;
  if (bc > ab && bc > ac) return 3;
  return 0;
}

// An inner node for children_set: its part multiset and the part multisets of its inner
// children.
struct NodeSig {
  Set parts;
  std::vector<Set> inner_children;  // sorted
  bool operator==(const NodeSig&) const = default;
  auto operator<=>(const NodeSig&) const = default;
};

Set node_sigs(const TreeNode& t, std::vector<NodeSig>& out) {
  if (t.leaf) return {t.part};
  NodeSig sig;
  for (const auto& c : t.children) {
    Set s = node_sigs(c, out);
    if (!c.leaf) sig.inner_children.push_back(s);
    sig.parts.insert(sig.parts.end(), s.begin(), s.end());
  }
  std::sort(sig.parts.begin(), sig.parts.end());
  std::sort(sig.inner_children.begin(), sig.inner_children.end());
  Set mine = sig.parts;
  out.push_back(std::move(sig));
  return mine;
}

}  // namespace

double subassembly_f1(const TreeNode& predicted, const TreeNode& truth, double* precision,
                      double* recall) {
  const auto p = inner_part_sets(predicted, false);
  const auto t = inner_part_sets(truth, false);
  Prf x;
  if (p.empty() && t.empty()) {
    x = {1, 1, 1};
  } else {
    x = set_prf(p, std::set<Set>(t.begin(), t.end()));
  }
  if (precision) *precision = x.p;
  if (recall) *recall = x.r;
  return x.f;
}

double subassembly_f1_max(const TreeNode& predicted, const TreeNode& truth,
                          const std::vector<int>& class_of, bool* proven, long enumerate_limit) {
  const auto p = inner_part_sets(predicted, false);
  const auto t = inner_part_sets(truth, false);
  if (proven) *proven = true;
  if (p.empty() && t.empty()) return 1.0;
  const std::set<Set> truth_sets(t.begin(), t.end());
  const int n = static_cast<int>(class_of.size());

  // The classes with more than one member, and how many relabellings they allow.
  std::map<int, std::vector<int>> members;
  for (int i = 0; i < n; ++i) members[class_of[i]].push_back(i);
  std::vector<std::vector<int>> classes;
  double count = 1;
  for (auto& [c, m] : members) {
    if (m.size() < 2) continue;
    for (std::size_t k = 2; k <= m.size(); ++k) count *= double(k);
    classes.push_back(m);
  }
  std::vector<int> sigma(n);
  for (int i = 0; i < n; ++i) sigma[i] = i;
  auto f1_of = [&](const std::vector<int>& s) { return set_prf(relabel(p, s), truth_sets).f; };
  double best = f1_of(sigma);
  if (classes.empty()) return best;

  // The upper bound: a relabelled set can only match a true set of the same class multiset.
  auto signature = [&](const Set& s) {
    Set sig;
    for (long id : s) sig.push_back(id >= 0 && id < n ? class_of[id] : -1 - id);
    std::sort(sig.begin(), sig.end());
    return sig;
  };
  std::multiset<Set> true_sigs;
  for (const Set& s : t) true_sigs.insert(signature(s));
  std::size_t bound = 0;
  for (const Set& s : p) {
    auto it = true_sigs.find(signature(s));
    if (it != true_sigs.end()) {
      ++bound;
      true_sigs.erase(it);
    }
  }
  const double upper = prf(bound, p.size(), bound, t.size()).f;

  if (count <= double(enumerate_limit)) {
    // Odometer over the classes: each class runs through its permutations in turn.
    std::vector<std::vector<int>> perm = classes;
    while (true) {
      for (std::size_t c = 0; c < classes.size(); ++c)
        for (std::size_t k = 0; k < classes[c].size(); ++k) sigma[classes[c][k]] = perm[c][k];
      best = std::max(best, f1_of(sigma));
      if (best >= upper) break;
      std::size_t c = 0;
      while (c < perm.size() && !std::next_permutation(perm[c].begin(), perm[c].end())) ++c;
      if (c == perm.size()) break;  // every class wrapped round: all visited
    }
    return best;
  }
  // Hill climb: take any transposition inside a class that raises F1, until none does.
  for (bool improved = true; improved && best < upper;) {
    improved = false;
    for (const auto& m : classes)
      for (std::size_t a = 0; a < m.size(); ++a)
        for (std::size_t b = a + 1; b < m.size(); ++b) {
          std::swap(sigma[m[a]], sigma[m[b]]);
          const double f = f1_of(sigma);
          if (f > best + 1e-12) {
            best = f;
            improved = true;
          } else {
            std::swap(sigma[m[a]], sigma[m[b]]);
          }
        }
  }
  if (proven) *proven = best >= upper - 1e-12;
  return best;
}

double triplet_agreement(const TreeNode& predicted, const TreeNode& truth, int n) {
  const bool valid = check_tree(predicted, n).valid();
  if (n < 3) return valid ? 1.0 : 0.0;
  std::map<long, std::vector<std::vector<int>>> pp, tp;
  std::vector<int> path;
  int next = 0;
  root_paths(collapse_single_children(predicted), path, next, pp);
  next = 0;
  root_paths(collapse_single_children(truth), path, next, tp);
  // A part that is not exactly one leaf of the prediction has no place: its triples disagree.
  auto once = [&](int i) {
    auto it = pp.find(i);
    return it != pp.end() && it->second.size() == 1;
  };
  long agree = 0, total = 0;
  for (int a = 0; a < n; ++a)
    for (int b = a + 1; b < n; ++b)
      for (int c = b + 1; c < n; ++c) {
        ++total;
        if (!once(a) || !once(b) || !once(c)) continue;
        const int tt = topology(tp.at(a)[0], tp.at(b)[0], tp.at(c)[0]);
        const int pt = topology(pp.at(a)[0], pp.at(b)[0], pp.at(c)[0]);
        agree += tt == pt;
      }
  return double(agree) / double(total);
}

ChildrenSet children_set(const TreeNode& predicted, const TreeNode& truth) {
  std::vector<NodeSig> p, t;
  node_sigs(collapse_single_children(predicted), p);
  node_sigs(collapse_single_children(truth), t);
  const std::set<NodeSig> ps(p.begin(), p.end()), ts(t.begin(), t.end());
  std::size_t mp = 0, mt = 0;
  for (const auto& s : p) mp += ts.count(s);
  for (const auto& s : t) mt += ps.count(s);
  const Prf x = prf(mp, p.size(), mt, t.size());
  return {x.p, x.r, x.f};
}

TreeScore score_tree(const Item& item, const TreeNode* predicted, const PartClasses& classes) {
  TreeScore s;
  s.item = item.id();
  s.category = item.category;
  s.parts_ct = item.parts_ct;
  const TreeNode truth = tree_from_assembly(item.assembly_tree);
  if (!predicted) {  // every metric 0
    s.missing = true;
    s.check = check_tree(TreeNode{}, item.parts_ct);
    return s;
  }
  s.check = check_tree(*predicted, item.parts_ct);
  s.valid = s.check.valid();
  std::vector<int> label = classes.class_of;
  if (static_cast<int>(label.size()) != item.parts_ct)
    label = identity_classes(item.parts_ct).class_of;
  s.exact = s.valid && canonical_form(*predicted) == canonical_form(truth);
  s.exact_classes = s.valid && canonical_form(*predicted, label) == canonical_form(truth, label);
  s.subassembly_f1 =
      subassembly_f1(*predicted, truth, &s.subassembly_precision, &s.subassembly_recall);
  s.subassembly_f1_classes = subassembly_f1_max(*predicted, truth, label, &s.classes_max_proven);
  // "1 when both have no sub-assembly" is for a valid tree: an invalid one with none gets 0.
  if (!s.valid && inner_part_sets(*predicted, false).empty()) {
    s.subassembly_precision = s.subassembly_recall = s.subassembly_f1 = 0;
    s.subassembly_f1_classes = 0;
  }
  s.triplets = triplet_agreement(*predicted, truth, item.parts_ct);
  const ChildrenSet cs = children_set(*predicted, truth);
  s.children_set_precision = cs.precision;
  s.children_set_recall = cs.recall;
  s.children_set_f1 = cs.f1;
  return s;
}

const std::vector<TreeMetricSpec>& tree_metric_table() {
  static const std::vector<TreeMetricSpec> table{
      {.key = "valid",
       .label = "Valid",
       .item_value = [](const TreeScore& s) { return s.valid ? 1.0 : 0.0; },
       .percent = true,
       .binary = true},
      {.key = "exact",
       .label = "Exact",
       .item_value = [](const TreeScore& s) { return s.exact ? 1.0 : 0.0; },
       .percent = true,
       .binary = true,
       .paired = true},
      {.key = "exact_classes",
       .label = "Exact (ident. parts)",
       .item_value = [](const TreeScore& s) { return s.exact_classes ? 1.0 : 0.0; },
       .percent = true,
       .binary = true,
       .paired = true},
      {.key = "subassembly_f1",
       .label = "Sub-asm. F1",
       .item_value = [](const TreeScore& s) { return s.subassembly_f1; },
       .paired = true},
      {.key = "subassembly_f1_classes",
       .label = "Sub-asm. F1 (ident. parts)",
       .item_value = [](const TreeScore& s) { return s.subassembly_f1_classes; },
       .paired = true},
      {.key = "triplets",
       .label = "Triplets",
       .item_value = [](const TreeScore& s) { return s.triplets; },
       .paired = true},
      {.key = "children_set_precision",
       .label = "children_set P",
       .item_value = [](const TreeScore& s) { return s.children_set_precision; },
       .in_paper = true},
      {.key = "children_set_recall",
       .label = "children_set R",
       .item_value = [](const TreeScore& s) { return s.children_set_recall; },
       .in_paper = true},
      {.key = "children_set_f1",
       .label = "children_set F1",
       .item_value = [](const TreeScore& s) { return s.children_set_f1; },
       .in_paper = true},
  };
  return table;
}

const TreeMetricSpec* find_tree_metric(std::string_view key) {
  for (const auto& m : tree_metric_table())
    if (key == m.key) return &m;
  return nullptr;
}

json tree_metrics_json(const TreeScore& s) {
  json j = json::object();
  for (const auto& m : tree_metric_table())
    j[m.key] = m.binary ? json(m.item_value(s) != 0) : json(m.item_value(s));
  return j;
}

const std::vector<std::string>& manual2skill_bucket_names() {
  static const std::vector<std::string> names{"2-4", "5-6", "7-8", "9-19"};
  return names;
}

std::string manual2skill_bucket(int n) {
  const auto& b = manual2skill_bucket_names();
  return n <= 4 ? b[0] : n <= 6 ? b[1] : n <= 8 ? b[2] : b[3];
}

}  // namespace rar
