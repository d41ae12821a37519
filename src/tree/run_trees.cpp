// Tree lines of a results file: what a tree line is scored on, and a run's tree rows (the
// run's tables, `report`, `score`).
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>

#include "rar/log.hpp"
#include "rar/report.hpp"
#include "rar/results.hpp"
#include "rar/tree.hpp"

namespace rar {
using nlohmann::json;

TreeCheckRecord tree_check_record(const TreeCheck& check) {
  return {check.missing, check.repeated, check.out_of_range, check.empty_nodes};
}

std::optional<TreeNode> scored_tree(const ResultLine& line) {
  const std::string* text = scored_tree_text(line);
  if (!text) return std::nullopt;
  const std::string where = (line.where.empty() ? std::string("results line") : line.where) + " (" +
                            line.config + " " + line.item + "): field 'tree'";
  try {
    return tree_from_json(json::parse(*text), where);
  } catch (const std::exception& e) {
    static std::mutex mu;
    static std::set<std::string> warned;
    std::lock_guard lock(mu);
    if (warned.insert(where).second) rar::log::warn("{}; scored as a missing tree", e.what());
    return std::nullopt;
  }
}

std::map<std::string, TreeNode> config_trees(const ResultsFile& results, const std::string& config,
                                             const std::vector<const Item*>& items) {
  std::map<std::string, TreeNode> out;
  for (const Item* item : items)
    if (const ResultLine* l = results.find(config, item->id()))
      if (std::optional<TreeNode> t = scored_tree(*l)) out.emplace(item->id(), std::move(*t));
  return out;
}

bool is_tree_config(const ResultsFile& results, const std::string& config) {
  for (const auto& [key, line] : results.lines)
    if (key.first == config) return line.is_tree();
  return false;
}

std::vector<TreeRow> run_tree_rows(const ResultsFile& results,
                                   const std::vector<std::string>& config_ids,
                                   const std::vector<const Item*>& items) {
  std::vector<TreeRow> rows;
  for (const std::string& id : config_ids)
    if (is_tree_config(results, id))
      rows.push_back({id, "run", config_trees(results, id, items), {}});
  return rows;
}

void add_tree_floor_rows(std::vector<TreeRow>& rows, const std::vector<const Item*>& items) {
  TreeRow flat{"flat", "floor", {}, {}}, chain{"chain", "floor", {}, {}};
  for (const Item* item : items) {
    flat.trees.emplace(item->id(), flat_tree(item->parts_ct));
    chain.trees.emplace(item->id(), left_deep_chain(item->parts_ct));
  }
  rows.push_back(std::move(flat));
  rows.push_back(std::move(chain));
}

std::vector<TreeRow> scored_run_tree_rows(const ResultsFile& results,
                                          const std::vector<std::string>& config_ids,
                                          const std::vector<const Item*>& items) {
  std::vector<TreeRow> rows = run_tree_rows(results, config_ids, items);
  if (rows.empty()) return rows;
  add_tree_floor_rows(rows, items);
  score_tree_rows(rows, items, {});
  return rows;
}

void add_report_tree_tables(Report& report, const std::vector<std::filesystem::path>& results,
                            const std::vector<const Item*>& items) {
  std::vector<TreeRow> rows;
  std::set<std::string> covered;
  for (std::size_t i = 0; i < results.size(); ++i) {
    const ResultsFile file = read_results(results[i], run_dir_name(results[i]));
    for (const auto& [key, line] : file.lines)
      if (line.is_tree()) covered.insert(line.item);
    for (TreeRow& row : run_tree_rows(file, file.configs, items)) {
      if (i > 0) row.label += " [" + run_dir_name(results[i]) + "]";
      rows.push_back(std::move(row));
    }
  }
  if (rows.empty()) return;
  std::vector<const Item*> scored;
  for (const Item* item : items)
    if (covered.count(item->id())) scored.push_back(item);
  add_tree_floor_rows(rows, scored);
  score_tree_rows(rows, scored, {});
  for (Table& t : tree_tables(rows, report.bootstrap)) report.tables.push_back(std::move(t));
  report.trees = tree_report_json(rows, report.bootstrap);
}

}  // namespace rar
