// The assembly-tree task (issue 24): in what order, as which sub-assemblies, an item is put
// together. The tree type (nested, children unordered), its JSON form, validation that
// reports missing, repeated and out-of-range parts (never repairs them), canonical forms,
// the tree metrics and their table (docs/METRICS.md, "Assembly trees"), the floors, the
// reader of published tree directories, and the interchangeable-part classes derived from
// the meshes (`rar-eval dataset equivalence`).
#pragma once

#include <filesystem>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "rar/dataset.hpp"
#include "rar/parse.hpp"
#include "rar/report.hpp"

namespace rar {

// A node of an assembly tree as given: a leaf holds a part id (any integer, possibly outside
// the item's range), an inner node a list of children whose order carries no meaning.
struct TreeNode {
  bool leaf = false;
  long part = -1;  // a leaf's part id
  std::vector<TreeNode> children;
  static TreeNode make_leaf(long id) { return TreeNode{true, id, {}}; }
};

TreeNode tree_from_assembly(const AssemblyNode& node);  // the dataset's assembly_tree

// A tree from JSON: an integer is a leaf, a list an inner node. Throws DataError naming
// `where` and the path inside the tree ("[1][0]") for anything else (a string, a float, an
// object) or nesting deeper than 64. Part ids are not checked here: check_tree does.
TreeNode tree_from_json(const nlohmann::json& j, const std::string& where);
nlohmann::json tree_to_json(const TreeNode& t);
std::string tree_to_string(const TreeNode& t);  // compact JSON, e.g. [[0,1],2]

// What is wrong with a tree of an item with n parts. A valid tree has every id 0..n-1 as a
// leaf exactly once and no empty inner node ([]).
struct TreeCheck {
  std::vector<int> missing;        // ids of [0, n) that are no leaf
  std::vector<int> repeated;       // ids of [0, n) that are more than one leaf (each once)
  std::vector<long> out_of_range;  // leaves outside [0, n), as given (each once)
  int empty_nodes = 0;             // inner nodes without children
  bool valid() const {
    return missing.empty() && repeated.empty() && out_of_range.empty() && empty_nodes == 0;
  }
  std::string describe() const;  // "missing 3, 5; repeated 2": "" when valid
};
TreeCheck check_tree(const TreeNode& t, int parts_ct);

// The same tree with every one-child inner node replaced by its child (a root with one
// child is the same tree as its child; so is any inner node with one child).
TreeNode collapse_single_children(const TreeNode& t);

// A string that two trees share exactly when they are the same unordered tree after
// collapse_single_children: a leaf is its id, an inner node "(" its children's forms sorted
// and joined by "," ")". With `label` (size n), every leaf id i in [0, n) is written as
// label[i] first (relabel by class); ids outside keep their value, prefixed "!".
std::string canonical_form(const TreeNode& t);
std::string canonical_form(const TreeNode& t, const std::vector<int>& label);

// The part sets of the inner nodes of collapse_single_children(t), each sorted, the set of
// them sorted and unique; with_root = false leaves out the root's. Ids are taken as given:
// a repeated id stays repeated and an out-of-range id stays, so such a set matches no set
// of a valid tree.
std::vector<std::vector<long>> inner_part_sets(const TreeNode& t, bool with_root);

// A model's answer to the tree prompt, {"tree": [...]}, read with the connection parser's
// fallbacks (rar/parse.hpp): strict (the whole answer), fenced (a ``` block), balanced (the
// first balanced {...} holding "tree"; a bare list is taken too), partial (a document cut
// at the token limit: the ids complete before the cut, their lists closed, lists the cut
// left empty dropped). The tree is checked against the part count, never repaired. Never
// throws.
struct TreeAnswer {
  ParseStrategy strategy = ParseStrategy::kNone;
  TreeNode tree;
  TreeCheck check;
  std::string error;  // why nothing was read (kNone), naming the item
  bool ok() const { return strategy != ParseStrategy::kNone; }
};
TreeAnswer parse_tree_answer(std::string_view text, const std::string& item_id, int parts_ct);

// ---------------------------------------------------------------------------------------
// Interchangeable parts: classes of identical parts of one item.
struct PartClasses {
  std::vector<int> class_of;  // part id -> smallest id of its class; size parts_ct
  // Pairs (a < b) of parts that are mirror images of each other and not equal: left and
  // right parts. Listed, never merged.
  std::vector<std::pair<int, int>> mirror_twins;
  bool complete = true;  // false: a part's mesh is missing, so its class is unknown (alone)
  std::string source;    // "official" (geometric_equivalence_relation), "meshes", "none"
  // The classes with more than one part, each sorted, in order of their smallest id.
  std::vector<std::vector<int>> groups() const;
};
PartClasses identity_classes(int parts_ct);  // every part alone; source "none"
// The connected components of the pairs `unions` over n parts (source "none": set it).
PartClasses classes_from_unions(int parts_ct, const std::vector<std::pair<int, int>>& unions);

// The classes of the official geometric_equivalence_relation of `item` (a key "i" and its
// listed "j" are one class; composite keys like "0,2,3" relate sub-assemblies, not parts,
// and are ignored). Throws DataError naming the item and field for an id outside [0, n) or
// a value that is not a part id list. Returns nullopt-like source "none" when the item has
// no such field.
PartClasses official_classes(const Item& item);

struct EquivalenceOptions {
  double tolerance = 1e-3;          // Hausdorff distance / bounding-box diagonal of the pair
  double prefilter = 0.02;          // area and principal extents within this relative gap
  int samples = 2000;               // area-sampled points per mesh (fixed seed)
  std::filesystem::path cache_dir;  // when set: <cache_dir>/equivalence/<hash>.json
  unsigned workers = 0;             // threads over items (0 = hardware concurrency)
};

// What the mesh comparison found for one pair, for the listing of `dataset equivalence`.
struct PairMatch {
  int a = 0, b = 0;
  double hausdorff = 0;  // / diagonal, of the best proper alignment
  double mirrored = 0;   // / diagonal, of the best alignment of b's mirror image
  bool equal = false, mirror = false;
};

struct ItemEquivalence {
  std::string item;
  PartClasses classes;              // source "meshes"
  std::vector<PairMatch> compared;  // the pairs that passed the prefilter
  double tolerance = 0;
  bool cached = false;  // read from the cache
};

// Derives the classes of `item` from its meshes (the recipe of docs/METRICS.md,
// "Interchangeable parts"), cached in options.cache_dir keyed by the meshes' content and the
// options. Throws std::runtime_error naming the item and file for a mesh that cannot be read.
ItemEquivalence derive_equivalence(const Item& item, const EquivalenceOptions& options = {});

// Comparison of two meshes by the same recipe (public for the tests).
PairMatch compare_part_meshes(const std::filesystem::path& a, const std::filesystem::path& b,
                              const EquivalenceOptions& options = {});

// The classes the tree metrics use for `item`: the official field when present, else the
// derived ones from `derived` (by item id) when given, else identity_classes.
PartClasses item_classes(const Item& item, const std::map<std::string, PartClasses>* derived);

// JSON of one item's equivalence ({"item", "classes", "mirror_twins", "complete", ...}).
nlohmann::json equivalence_json(const ItemEquivalence& e);

// ---------------------------------------------------------------------------------------
// Metrics (docs/METRICS.md, "Assembly trees").

struct TreeScore {
  std::string item, category;
  int parts_ct = 0;
  bool missing = false;  // no tree given: scored as an empty (invalid) tree
  TreeCheck check;
  bool valid = false;
  bool exact = false;          // canonical forms equal (and valid)
  bool exact_classes = false;  // canonical forms after relabelling by class equal (and valid)
  double subassembly_precision = 0, subassembly_recall = 0, subassembly_f1 = 0;
  double subassembly_f1_classes = 0;  // the max over class-preserving relabellings found
  bool classes_max_proven = true;     // subassembly_f1_classes is the true max (see METRICS.md)
  double triplets = 0;                // share of part triples with the same rooted topology
  double children_set_precision = 0, children_set_recall = 0, children_set_f1 = 0;
};

// Scores `predicted` (nullptr: missing) against item.assembly_tree with the item's classes.
TreeScore score_tree(const Item& item, const TreeNode* predicted, const PartClasses& classes);

// The per-item metric functions, each alone (the score above calls them).
double subassembly_f1(const TreeNode& predicted, const TreeNode& truth, double* precision = nullptr,
                      double* recall = nullptr);
// Max of subassembly_f1 over relabellings of the predicted leaves that keep each part in its
// class. Enumerates every such relabelling when there are at most `enumerate_limit`, else a
// hill climb over transpositions from the identity (a lower bound); *proven says whether the
// value is the max (enumerated, or equal to the upper bound of class-signature matching).
double subassembly_f1_max(const TreeNode& predicted, const TreeNode& truth,
                          const std::vector<int>& class_of, bool* proven = nullptr,
                          long enumerate_limit = 100000);
double triplet_agreement(const TreeNode& predicted, const TreeNode& truth, int parts_ct);
struct ChildrenSet {
  double precision = 0, recall = 0, f1 = 0;
};
ChildrenSet children_set(const TreeNode& predicted, const TreeNode& truth);

// The tree metric table: a sibling of metric_table() (rar/metrics.hpp) with the same shape,
// over TreeScore. The tree table, JSON and bootstrap iterate it.
struct TreeMetricSpec {
  const char* key;
  const char* label;
  double (*item_value)(const TreeScore&);
  bool percent = false;
  bool higher_is_better = true;
  bool binary = false;
  bool in_paper = false;
  bool paired = false;
};
const std::vector<TreeMetricSpec>& tree_metric_table();
const TreeMetricSpec* find_tree_metric(std::string_view key);
nlohmann::json tree_metrics_json(const TreeScore& s);

// Manual2Skill's part-count buckets: "2-4", "5-6", "7-8", "9-19" (n < 2 in the first,
// n > 19 in the last).
std::string manual2skill_bucket(int parts_ct);
const std::vector<std::string>& manual2skill_bucket_names();

// ---------------------------------------------------------------------------------------
// Floors and references: trees made without a model.

TreeNode flat_tree(int parts_ct);        // one node joining every part (SingleStep)
TreeNode left_deep_chain(int parts_ct);  // ((((0,1),2),3)...): one part added per step
// The hub decomposition of a connection graph (docs/METRICS.md, "Trees from a graph").
TreeNode tree_from_graph(int parts_ct, const EdgeSet& edges);

// Trees read from a directory of per-item files: <dir>/<Category>/<name>/tree.json holding
// the nested list, or a JSON string whose content is it (Manual2Skill's form). An item
// without a file is absent from the map; a file that does not decode to a tree is listed in
// `unreadable` (item id -> reason) and scored as missing.
struct TreeDir {
  std::map<std::string, TreeNode> trees;
  std::map<std::string, std::string> unreadable;
};
TreeDir read_tree_dir(const std::filesystem::path& dir, const std::vector<const Item*>& items);

// ---------------------------------------------------------------------------------------
// The tree table: rows of trees scored over items, with bootstrap intervals.

struct TreeRow {
  std::string label;
  std::string kind;                       // "floor", "reference", "published", "run"
  std::map<std::string, TreeNode> trees;  // by item id; an absent item is scored as missing
  std::vector<TreeScore> scores;          // filled by score_tree_rows, in the items' order
};

// Scores every row on `items` with each item's classes (by item id; identity when absent).
void score_tree_rows(std::vector<TreeRow>& rows, const std::vector<const Item*>& items,
                     const std::map<std::string, PartClasses>& classes);

// The tables of scored rows: every metric of tree_metric_table() with its percentile
// bootstrap interval over items (as for connections), then sub-assembly F1 and exact match
// up to identical parts by the paper's buckets and by Manual2Skill's.
std::vector<Table> tree_tables(const std::vector<TreeRow>& rows, const BootstrapOptions& options);
// Every figure of the tables, and every item's metrics, as JSON.
nlohmann::json tree_report_json(const std::vector<TreeRow>& rows, const BootstrapOptions& options);

// ---------------------------------------------------------------------------------------
// Tree lines of a results file (rar/results.hpp): the run's `tree` task.

struct ResultLine;
struct ResultsFile;
struct TreeCheckRecord;
TreeCheckRecord tree_check_record(const TreeCheck& check);  // as a results line holds it
// What a tree line is scored on (scored_tree_text: the recorded tree when its status scores
// entries), read into a tree; none (scored as missing) otherwise. A recorded tree that is
// no tree (a string leaf, written by hand) is none too, with a warning naming the line.
std::optional<TreeNode> scored_tree(const ResultLine& line);
// The trees of `config`'s lines for `items`, by item id (absent: scored as missing).
std::map<std::string, TreeNode> config_trees(const ResultsFile& results, const std::string& config,
                                             const std::vector<const Item*>& items);
// Whether `config`'s lines in `results` are tree lines (the tree task's configs).
bool is_tree_config(const ResultsFile& results, const std::string& config);
// A "run" row (unscored) for each tree config of `config_ids`, labelled by its id.
std::vector<TreeRow> run_tree_rows(const ResultsFile& results,
                                   const std::vector<std::string>& config_ids,
                                   const std::vector<const Item*>& items);
// Appends the floors every run's tree table has beside it (the flat tree and the left-deep
// chain: no meshes needed) on `items`.
void add_tree_floor_rows(std::vector<TreeRow>& rows, const std::vector<const Item*>& items);
// The run's tables and summary.json, `score` and `report`: the tree configs of `config_ids`
// (none: no rows) and the floors, scored on `items` with their official classes (identity
// where the dataset has none).
std::vector<TreeRow> scored_run_tree_rows(const ResultsFile& results,
                                          const std::vector<std::string>& config_ids,
                                          const std::vector<const Item*>& items);
// `report`'s tree tables: the tree configs of every results path (labelled "config", or
// "config [run]" beside the first path's, as the report labels its runs), with the floors,
// on those of `items` that any tree line covers; appended to report.tables, and their
// figures to report.trees. Nothing when no path has a tree config.
struct Report;
void add_report_tree_tables(Report& report, const std::vector<std::filesystem::path>& results,
                            const std::vector<const Item*>& items);

// ---------------------------------------------------------------------------------------
// What `rar-eval trees` and `rar-eval dataset equivalence` do (the CLI only wires flags).

// The floors and references a tree table can hold, in table order: "flat" (one node joining
// every part: IKEA-Manual's SingleStep), "chain" (left-deep chain in id order), "geometric"
// (the hub decomposition of the geometric contact predictor's graph) and "connections" (the
// hub decomposition of the ground-truth connections: a reference, it reads the truth).
const std::vector<std::string>& tree_floor_names();

struct TreeReportOptions {
  std::vector<std::pair<std::string, std::filesystem::path>> published;  // label, directory
  std::vector<std::string> floors = tree_floor_names();
  BootstrapOptions bootstrap;
  std::filesystem::path work_dir;  // caches: contacts (geometric), equivalence
  bool derive_classes = true;      // derive classes from meshes where the official field is absent
  EquivalenceOptions equivalence;  // cache_dir is set to work_dir
  unsigned workers = 0;
};

struct TreeReport {
  std::vector<TreeRow> rows;                   // published rows first, then the floors
  std::map<std::string, PartClasses> classes;  // by item id: what the metrics used
  std::vector<Table> tables;
  nlohmann::json json;  // tree_report_json plus each item's classes
};

// Throws std::invalid_argument for an unknown floor, DataError for a published directory
// that does not exist.
TreeReport build_tree_report(const Dataset& dataset, const std::vector<const Item*>& items,
                             const TreeReportOptions& options);

// Every item's classes by the mesh recipe (parallel over items), in the items' order; and
// its table: item, parts, source, classes, mirror twins, complete; then totals.
std::vector<ItemEquivalence> derive_equivalences(const std::vector<const Item*>& items,
                                                 const EquivalenceOptions& options);
std::vector<Table> equivalence_tables(const std::vector<const Item*>& items,
                                      const std::vector<ItemEquivalence>& derived);

}  // namespace rar
