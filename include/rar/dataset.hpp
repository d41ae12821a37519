// The IKEA-Manual dataset: items, their ground-truth connections and which asset files exist.
//
// A Dataset is loaded once from a data dir in the official layout
//   <root>/main_data.json
//   <root>/parts/<Category>/<name>/NN.obj      (part id i is file {i:02d}.obj)
//   <root>/pdfs/<Category>/<name>/K.pdf        (K = 0, 1, ...; page order follows K)
// and is read-only afterwards, so it can be shared by every worker of a run.
//
// Schema errors in main_data.json are fatal (DataError, exit code 3) because no item can
// be trusted after one; a missing mesh or manual only flags that item.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace rar {

// An undirected connection between two parts, always stored with first < second.
using Edge = std::pair<int, int>;
using EdgeSet = std::vector<Edge>;  // sorted, unique, first < second

// Normalizes (i, j) to (min, max).
inline Edge make_edge(int i, int j) { return i < j ? Edge{i, j} : Edge{j, i}; }

// Thrown for input that cannot be used: the message names the file, the item and the
// field, and says what was expected.
class DataError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One annotated assembly step of the official file (absent from the copy in ../shared).
// Sub-assemblies are comma-joined part ids ("0,1,2"); they are kept as parsed id lists.
struct Step {
  int page_id = 0;                      // 1-based page of the manual
  std::vector<std::vector<int>> parts;  // sub-assemblies taking part
  std::vector<std::pair<std::vector<int>, std::vector<int>>> connections;  // joined pairs
};

// A node of the assembly tree: a leaf is a part id, an inner node a list of children.
struct AssemblyNode {
  int part = -1;  // >= 0 for a leaf
  std::vector<AssemblyNode> children;
  bool is_leaf() const { return part >= 0; }
};

// Which files of an item exist on disk.
struct AssetStatus {
  std::vector<std::filesystem::path> meshes;   // size parts_ct; empty path = missing
  std::vector<int> missing_parts;              // part ids whose OBJ is absent
  std::vector<std::filesystem::path> manuals;  // 0.pdf, 1.pdf, ... in page order
  bool complete() const { return missing_parts.empty() && !manuals.empty(); }
};

struct Item {
  std::string category;
  std::string name;
  int parts_ct = 0;
  AssemblyNode assembly_tree;
  EdgeSet connections;  // ground truth (connection_relation), normalized
  std::vector<Step> steps;
  std::map<std::string, std::vector<std::string>> geometric_equivalence;
  AssetStatus assets;

  // "Category/name": how items are addressed on the command line and in results.
  std::string id() const { return category + "/" + name; }
  // The number of candidate pairs n(n-1)/2.
  long candidate_pairs() const { return static_cast<long>(parts_ct) * (parts_ct - 1) / 2; }
};

// Part-count buckets of the paper's Table 4.
std::string part_bucket(int parts_ct);                // "1-5", "6-10", "11-15", "16+"
const std::vector<std::string>& part_bucket_names();  // in table order

class Dataset {
 public:
  // Loads main_data.json under root and looks up every item's files.
  // Throws DataError on malformed JSON (file, line, column) or a schema error.
  static Dataset load(const std::filesystem::path& root);

  // Parses main_data.json text only; `source` names it in errors. Asset lookup is skipped
  // when root is empty.
  static Dataset parse(const std::string& json_text, const std::string& source,
                       const std::filesystem::path& root = {});

  const std::filesystem::path& root() const { return root_; }
  const std::vector<Item>& items() const { return items_; }

  // The item addressed as "Category/name", or nullptr.
  const Item* find(const std::string& id) const;

  // Resolves a comma-separated list of ids (or "all"/empty for every item) to items in
  // dataset order. Throws DataError naming the first unknown id.
  std::vector<const Item*> select(const std::string& ids) const;

 private:
  std::filesystem::path root_;
  std::vector<Item> items_;
  std::map<std::string, std::size_t> index_;
};

// The data dir to use when none is given: $RAR_DATA, else ./rar-data (what
// tools/fetch-data.sh lays out), else ../shared/ikea-manual when it is already unpacked.
std::filesystem::path default_data_dir();

}  // namespace rar
