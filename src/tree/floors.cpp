// Trees made without a model (floors and references) and trees read from a directory.
#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>

#include "rar/log.hpp"
#include "rar/tree.hpp"

namespace rar {
using nlohmann::json;

TreeNode flat_tree(int n) {
  TreeNode t;
  for (int i = 0; i < n; ++i) t.children.push_back(TreeNode::make_leaf(i));
  return t;
}

TreeNode left_deep_chain(int n) {
  if (n <= 1) return flat_tree(n);
  TreeNode t;
  t.children = {TreeNode::make_leaf(0), TreeNode::make_leaf(1)};
  for (int i = 2; i < n; ++i) {
    TreeNode up;
    up.children = {std::move(t), TreeNode::make_leaf(i)};
    t = std::move(up);
  }
  return t;
}

namespace {

using Adjacency = std::vector<std::vector<int>>;

// The connected components of the subgraph induced by `verts` (sorted), each sorted, in
// order of their smallest vertex.
std::vector<std::vector<int>> components(const std::vector<int>& verts, const Adjacency& adj) {
  std::vector<char> in(adj.size(), 0), seen(adj.size(), 0);
  for (int v : verts) in[v] = 1;
  std::vector<std::vector<int>> out;
  for (int s : verts) {
    if (seen[s]) continue;
    std::vector<int> comp, stack{s};
    seen[s] = 1;
    while (!stack.empty()) {
      int v = stack.back();
      stack.pop_back();
      comp.push_back(v);
      for (int w : adj[v])
        if (in[w] && !seen[w]) seen[w] = 1, stack.push_back(w);
    }
    std::sort(comp.begin(), comp.end());
    out.push_back(std::move(comp));
  }
  return out;
}

TreeNode decompose(const std::vector<int>& verts, const Adjacency& adj) {
  if (verts.size() == 1) return TreeNode::make_leaf(verts[0]);
  TreeNode t;
  auto comps = components(verts, adj);
  if (comps.size() > 1) {  // disconnected: the root joins the components' trees
    for (const auto& c : comps) t.children.push_back(decompose(c, adj));
    return t;
  }
  // Connected: the hub (most neighbours inside, smallest id on a tie) is joined last to the
  // sub-assemblies that are left when it is taken away.
  std::vector<char> in(adj.size(), 0);
  for (int v : verts) in[v] = 1;
  int hub = verts[0], best = -1;
  for (int v : verts) {
    int d = 0;
    for (int w : adj[v]) d += in[w];
    if (d > best) best = d, hub = v;
  }
  std::vector<int> rest;
  for (int v : verts)
    if (v != hub) rest.push_back(v);
  t.children.push_back(TreeNode::make_leaf(hub));
  for (const auto& c : components(rest, adj)) t.children.push_back(decompose(c, adj));
  return t;
}

}  // namespace

TreeNode tree_from_graph(int n, const EdgeSet& edges) {
  if (n <= 1) return flat_tree(n);
  Adjacency adj(n);
  for (auto [a, b] : edges) {
    if (a < 0 || b < 0 || a >= n || b >= n || a == b) continue;
    adj[a].push_back(b);
    adj[b].push_back(a);
  }
  std::vector<int> all(n);
  for (int i = 0; i < n; ++i) all[i] = i;
  return decompose(all, adj);
}

TreeDir read_tree_dir(const std::filesystem::path& dir, const std::vector<const Item*>& items) {
  if (!std::filesystem::is_directory(dir))
    throw DataError(fmt::format("{}: not a directory of tree files", dir.string()));
  TreeDir out;
  for (const Item* item : items) {
    const auto file = dir / item->category / item->name / "tree.json";
    if (!std::filesystem::exists(file)) continue;
    std::ifstream in(file, std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    try {
      json j = json::parse(text);
      if (j.is_string()) j = json::parse(j.get<std::string>());  // Manual2Skill's form
      out.trees[item->id()] = tree_from_json(j, file.string());
    } catch (const json::exception& e) {
      out.unreadable[item->id()] =
          fmt::format("{}: not JSON of a tree: {}", file.string(), e.what());
    } catch (const DataError& e) {
      out.unreadable[item->id()] = e.what();
    }
  }
  for (const auto& [id, why] : out.unreadable) rar::log::warn("{}: scored as missing: {}", id, why);
  return out;
}

}  // namespace rar
