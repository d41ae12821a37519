// The task registry: what is asked of an item. A task is its entry here and its prompt
// files in prompts/ (rar/methods.hpp, "tasks").
#include <algorithm>
#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/methods.hpp"
#include "rar/parse.hpp"
#include "rar/tree.hpp"

namespace rar {
namespace {

using json = nlohmann::json;

TaskAnswer parse_connections_answer(std::string_view text, const Item& item) {
  const ParseResult p = parse_connections(text, item.id(), item.parts_ct);
  TaskAnswer a;
  if (p.ok()) a.strategy = to_string(p.strategy);
  a.error = p.error;
  a.partial = p.partial();
  a.entries = {p.prediction.edges.begin(), p.prediction.edges.end()};
  a.dropped = DroppedEntries{p.prediction.out_of_range, p.prediction.self_loops,
                             p.prediction.duplicates, p.malformed_entries};
  a.count = a.entries.size();
  return a;
}

std::size_t leaf_count(const TreeNode& t) {
  if (t.leaf) return 1;
  std::size_t n = 0;
  for (const TreeNode& c : t.children) n += leaf_count(c);
  return n;
}

TaskAnswer parse_tree(std::string_view text, const Item& item) {
  const TreeAnswer p = parse_tree_answer(text, item.id(), item.parts_ct);
  TaskAnswer a;
  a.error = p.error;
  if (!p.ok()) return a;
  a.strategy = to_string(p.strategy);
  a.partial = p.strategy == ParseStrategy::kPartial;
  a.tree = tree_to_string(p.tree);
  a.tree_check = tree_check_record(p.check);
  a.problems = p.check.describe();
  a.count = leaf_count(p.tree);
  return a;
}

// The tree task's oracle: the item's own manual (every page) and its ground-truth
// connections, so that what is left to infer is the order and the grouping.
Retrieved retrieve_tree_oracle(const PromptSet& prompts, MaterialSource& materials,
                               const MethodConfig&, const Item& target) {
  std::vector<std::filesystem::path> pages = materials.manual_pages(target);
  if (pages.empty()) throw MissingMaterial(target.id() + ": its manual has no readable pages");
  json conns = json::array();
  for (const Edge& e : target.connections)
    conns.push_back({{"part1", e.first}, {"part2", e.second}});
  Retrieved r;
  r.content.push_back(
      {prompts.render("tree_oracle", {{"connections", json{{"connections", conns}}.dump()},
                                      {"pages", std::to_string(pages.size())}}),
       {}});
  for (const auto& p : pages) r.content.push_back({"", p});
  r.items.push_back(target.id());
  return r;
}

}  // namespace

const std::vector<TaskSpec>& task_registry() {
  static const std::vector<TaskSpec> registry = {
      {.name = kConnectionsTask,
       .summary = "which parts are directly connected: a list of part pairs",
       .id_prefix = "",
       .system_template = "system",
       .answer_template = "answer",
       .response_format = "response_format.json",
       .parse = parse_connections_answer},
      {.name = kTreeTask,
       .summary = "the assembly tree: which sub-assemblies are joined, in what order (a nested "
                  "list of part ids)",
       .id_prefix = "tree/",
       .system_template = "tree_system",
       .answer_template = "tree_answer",
       .response_format = "tree_response_format.json",
       .overrides = {{"oracle", {"tree_oracle"}, retrieve_tree_oracle}},
       .parse = parse_tree},
  };
  return registry;
}

const TaskSpec* find_task(const std::string& name) {
  for (const TaskSpec& t : task_registry())
    if (t.name == name) return &t;
  return nullptr;
}

const std::vector<std::string>& task_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const TaskSpec& t : task_registry()) n.push_back(t.name);
    return n;
  }();
  return names;
}

const TaskSpec& task_of_config_id(const std::string& config_id) {
  for (const TaskSpec& t : task_registry())
    if (!t.id_prefix.empty() && config_id.rfind(t.id_prefix, 0) == 0) return t;
  return task_registry().front();
}

const TaskMethodOverride* TaskSpec::override_of(const std::string& method) const {
  for (const TaskMethodOverride& o : overrides)
    if (o.method == method) return &o;
  return nullptr;
}

std::vector<std::string> TaskSpec::templates_of(const MethodSpec& method) const {
  std::vector<std::string> names{system_template, "baseline", answer_template};
  const TaskMethodOverride* o = override_of(method.name);
  const std::vector<std::string>& own = o ? o->prompt_files : method.prompt_files;
  names.insert(names.end(), own.begin(), own.end());
  return names;
}

}  // namespace rar
