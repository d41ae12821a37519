#include "rar/dataset.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

namespace rar {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Context for error messages: "<file>: item #k (Category/name): field 'x': ..."
struct Where {
  const std::string& source;
  std::size_t index;
  std::string id;  // empty until category and name are known
  std::string operator()(const std::string& field) const {
    std::string item =
        id.empty() ? fmt::format("item #{}", index) : fmt::format("item #{} ({})", index, id);
    return fmt::format("{}: {}: field '{}'", source, item, field);
  }
};

const char* type_name(const json& j) { return j.type_name(); }

const json& require(const json& obj, const char* field, const Where& at) {
  auto it = obj.find(field);
  if (it == obj.end()) throw DataError(at(field) + ": missing");
  return *it;
}

std::string get_string(const json& obj, const char* field, const Where& at) {
  const json& v = require(obj, field, at);
  if (!v.is_string())
    throw DataError(fmt::format("{}: expected a string, got {}", at(field), type_name(v)));
  return v.get<std::string>();
}

int get_int(const json& v, const std::string& what) {
  if (!v.is_number_integer())
    throw DataError(fmt::format("{}: expected an integer, got {}", what, type_name(v)));
  auto x = v.get<long long>();
  if (x < INT32_MIN || x > INT32_MAX) throw DataError(what + ": integer out of range");
  return static_cast<int>(x);
}

// A category or name becomes a path component: it must not escape the data dir.
void check_path_component(const std::string& s, const char* field, const Where& at) {
  if (s.empty()) throw DataError(at(field) + ": empty");
  if (s == "." || s == ".." || s.find('/') != std::string::npos ||
      s.find('\\') != std::string::npos || s.find('\0') != std::string::npos)
    throw DataError(
        fmt::format("{}: '{}' is not a plain name (no '/', '\\', '..' allowed)", at(field), s));
}

AssemblyNode parse_tree(const json& j, int n, const std::string& what, int depth = 0) {
  if (depth > 64) throw DataError(what + ": nested too deeply");
  AssemblyNode node;
  if (j.is_number_integer()) {
    node.part = get_int(j, what);
    if (node.part < 0 || node.part >= n)
      throw DataError(fmt::format("{}: part id {} outside [0, {})", what, node.part, n));
    return node;
  }
  if (!j.is_array())
    throw DataError(fmt::format("{}: expected a part id or a list, got {}", what, type_name(j)));
  for (const auto& c : j) node.children.push_back(parse_tree(c, n, what, depth + 1));
  return node;
}

// "0,1,2" -> {0, 1, 2}; each id checked against n.
std::vector<int> parse_subassembly(const json& j, int n, const std::string& what) {
  std::vector<int> ids;
  if (j.is_number_integer()) {
    ids.push_back(get_int(j, what));
  } else if (j.is_string()) {
    std::stringstream ss(j.get<std::string>());
    std::string tok;
    while (std::getline(ss, tok, ',')) {
      char* end = nullptr;
      long v = std::strtol(tok.c_str(), &end, 10);
      if (tok.empty() || *end != '\0')
        throw DataError(fmt::format("{}: '{}' is not a comma-joined list of part ids", what,
                                    j.get<std::string>()));
      ids.push_back(static_cast<int>(v));
    }
  } else {
    throw DataError(
        fmt::format("{}: expected a string like \"0,1,2\", got {}", what, type_name(j)));
  }
  for (int id : ids)
    if (id < 0 || id >= n)
      throw DataError(fmt::format("{}: part id {} outside [0, {})", what, id, n));
  return ids;
}

std::vector<Step> parse_steps(const json& j, int n, const Where& at) {
  if (!j.is_array())
    throw DataError(fmt::format("{}: expected a list, got {}", at("steps"), type_name(j)));
  std::vector<Step> steps;
  for (std::size_t s = 0; s < j.size(); ++s) {
    const json& sj = j[s];
    std::string base = fmt::format("{}[{}]", at("steps"), s);
    if (!sj.is_object()) throw DataError(base + ": expected an object");
    Step step;
    if (auto it = sj.find("page_id"); it != sj.end()) {
      step.page_id = get_int(*it, base + ".page_id");
      if (step.page_id < 1) throw DataError(base + ".page_id: pages are 1-based");
    }
    if (auto it = sj.find("parts"); it != sj.end()) {
      if (!it->is_array()) throw DataError(base + ".parts: expected a list");
      for (const auto& p : *it) step.parts.push_back(parse_subassembly(p, n, base + ".parts"));
    }
    if (auto it = sj.find("connections"); it != sj.end()) {
      if (!it->is_array()) throw DataError(base + ".connections: expected a list");
      for (const auto& c : *it) {
        if (!c.is_array() || c.size() != 2)
          throw DataError(base + ".connections: expected pairs [a, b] of sub-assemblies");
        step.connections.emplace_back(parse_subassembly(c[0], n, base + ".connections"),
                                      parse_subassembly(c[1], n, base + ".connections"));
      }
    }
    steps.push_back(std::move(step));
  }
  return steps;
}

EdgeSet parse_connections(const json& j, int n, const Where& at) {
  const std::string what = at("connection_relation");
  if (!j.is_array())
    throw DataError(fmt::format("{}: expected a list of pairs, got {}", what, type_name(j)));
  std::set<Edge> seen;
  for (std::size_t k = 0; k < j.size(); ++k) {
    const json& p = j[k];
    if (!p.is_array() || p.size() != 2)
      throw DataError(fmt::format("{}[{}]: expected a pair [i, j], got {}", what, k, p.dump()));
    // The context string is formatted only for a bad value: there are ~1,000 pairs.
    auto part_id = [&](const json& v, int side) {
      if (v.is_number_integer()) {
        const auto x = v.get<long long>();
        if (x >= INT32_MIN && x <= INT32_MAX) return static_cast<int>(x);
      }
      return get_int(v, fmt::format("{}[{}][{}]", what, k, side));
    };
    int a = part_id(p[0], 0);
    int b = part_id(p[1], 1);
    if (a < 0 || a >= n || b < 0 || b >= n)
      throw DataError(fmt::format("{}: pair [{}, {}] names a part outside [0, {})", what, a, b, n));
    if (a == b) throw DataError(fmt::format("{}: pair [{}, {}] is a self-loop", what, a, b));
    if (!seen.insert(make_edge(a, b)).second)
      throw DataError(fmt::format("{}: pair [{}, {}] is a duplicate", what, a, b));
  }
  return EdgeSet(seen.begin(), seen.end());
}

// Whether `name` is a regular file in the directory open as `dir` (-1: the directory is
// absent, so nothing in it exists).
bool regular_file_in(int dir, const char* name) {
  struct stat st;
  return dir >= 0 && fstatat(dir, name, &st, 0) == 0 && S_ISREG(st.st_mode);
}

// Every command loads the dataset, and this runs for each of its 754 meshes: the item's two
// directories are opened once and their files looked up relative to them, instead of
// walking the whole path of each file (a third of `rar-eval score`'s work before this).
AssetStatus find_assets(const fs::path& root, const Item& item) {
  AssetStatus st;
  const fs::path parts = root / "parts" / item.category / item.name;
  const fs::path pdfs = root / "pdfs" / item.category / item.name;
  const int parts_dir = open(parts.c_str(), O_PATH | O_DIRECTORY | O_CLOEXEC);
  const int pdfs_dir = open(pdfs.c_str(), O_PATH | O_DIRECTORY | O_CLOEXEC);
  char name[32];
  st.meshes.reserve(static_cast<std::size_t>(item.parts_ct));
  for (int i = 0; i < item.parts_ct; ++i) {
    std::snprintf(name, sizeof name, "%02d.obj", i);
    if (regular_file_in(parts_dir, name)) {
      st.meshes.push_back(parts / name);
    } else {
      st.meshes.emplace_back();
      st.missing_parts.push_back(i);
    }
  }
  for (int k = 0;; ++k) {
    std::snprintf(name, sizeof name, "%d.pdf", k);
    if (!regular_file_in(pdfs_dir, name)) break;
    st.manuals.push_back(pdfs / name);
  }
  if (parts_dir >= 0) close(parts_dir);
  if (pdfs_dir >= 0) close(pdfs_dir);
  return st;
}

// nlohmann reports a byte offset; people want a line and a column.
std::pair<std::size_t, std::size_t> line_column(const std::string& text, std::size_t byte) {
  std::size_t line = 1, col = 1;
  for (std::size_t i = 0; i < byte && i < text.size(); ++i) {
    if (text[i] == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
  }
  return {line, col};
}

}  // namespace

const std::vector<std::string>& part_bucket_names() {
  static const std::vector<std::string> names{"1-5", "6-10", "11-15", "16+"};
  return names;
}

std::string part_bucket(int n) {
  const auto& b = part_bucket_names();
  return n <= 5 ? b[0] : n <= 10 ? b[1] : n <= 15 ? b[2] : b[3];
}

Dataset Dataset::parse(const std::string& text, const std::string& source, const fs::path& root) {
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::parse_error& e) {
    auto [line, col] = line_column(text, e.byte == 0 ? 0 : e.byte - 1);
    std::string msg = e.what();
    if (auto pos = msg.find(": syntax error"); pos != std::string::npos) msg = msg.substr(pos + 2);
    throw DataError(fmt::format("{}:{}:{}: malformed JSON: {}", source, line, col, msg));
  } catch (const json::exception& e) {  // out_of_range: a number like 1e999 (found by fuzzing)
    throw DataError(fmt::format("{}: malformed JSON: {}", source, e.what()));
  }
  if (!doc.is_array())
    throw DataError(fmt::format("{}: expected a list of items at the top level, got {}", source,
                                type_name(doc)));
  Dataset ds;
  ds.root_ = root;
  for (std::size_t k = 0; k < doc.size(); ++k) {
    const json& j = doc[k];
    Where at{source, k, {}};
    if (!j.is_object())
      throw DataError(
          fmt::format("{}: item #{}: expected an object, got {}", source, k, type_name(j)));
    Item item;
    item.category = get_string(j, "category", at);
    item.name = get_string(j, "name", at);
    check_path_component(item.category, "category", at);
    check_path_component(item.name, "name", at);
    at.id = item.id();
    item.parts_ct = get_int(require(j, "parts_ct", at), at("parts_ct"));
    if (item.parts_ct < 1 || item.parts_ct > 1000)
      throw DataError(
          fmt::format("{}: {} is not a plausible part count", at("parts_ct"), item.parts_ct));
    if (auto it = j.find("assembly_tree"); it != j.end())
      item.assembly_tree = parse_tree(*it, item.parts_ct, at("assembly_tree"));
    item.connections = parse_connections(require(j, "connection_relation", at), item.parts_ct, at);
    if (auto it = j.find("steps"); it != j.end() && !it->is_null())
      item.steps = parse_steps(*it, item.parts_ct, at);
    if (auto it = j.find("geometric_equivalence_relation"); it != j.end() && !it->is_null()) {
      if (!it->is_object())
        throw DataError(at("geometric_equivalence_relation") + ": expected an object");
      for (const auto& [key, val] : it->items()) {
        std::string what = at("geometric_equivalence_relation") + "." + key;
        if (!val.is_array()) throw DataError(what + ": expected a list of strings");
        auto& out = item.geometric_equivalence[key];
        for (const auto& s : val) {
          if (!s.is_string()) throw DataError(what + ": expected a list of strings");
          out.push_back(s.get<std::string>());
        }
      }
    }
    if (ds.index_.count(item.id()))
      throw DataError(fmt::format("{}: item #{} ({}): duplicate item", source, k, item.id()));
    if (!root.empty()) item.assets = find_assets(root, item);
    ds.index_[item.id()] = ds.items_.size();
    ds.items_.push_back(std::move(item));
  }
  return ds;
}

Dataset Dataset::load(const fs::path& root) {
  fs::path file = root / "main_data.json";
  std::error_code ec;
  if (!fs::exists(file, ec))
    throw DataError(
        fmt::format("{}: not found (is --data/$RAR_DATA a dataset root? run "
                    "tools/fetch-data.sh)",
                    file.string()));
  std::string text;
  try {
    std::ifstream in(file, std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    if (!in) throw std::runtime_error("read failed");
    text = ss.str();
  } catch (const std::exception&) {
    throw DataError(fmt::format("{}: cannot be read", file.string()));
  }
  return parse(text, file.string(), root);
}

const Item* Dataset::find(const std::string& id) const {
  auto it = index_.find(id);
  return it == index_.end() ? nullptr : &items_[it->second];
}

std::vector<const Item*> Dataset::select(const std::string& ids) const {
  std::vector<const Item*> out;
  if (ids.empty() || ids == "all") {
    for (const auto& it : items_) out.push_back(&it);
    return out;
  }
  std::set<std::string> wanted;
  std::stringstream ss(ids);
  std::string tok;
  while (std::getline(ss, tok, ',')) {
    if (tok.empty()) continue;
    // A bare category selects all its items.
    bool any = false;
    if (tok.find('/') == std::string::npos) {
      for (const auto& it : items_)
        if (it.category == tok) wanted.insert(it.id()), any = true;
    } else if (find(tok)) {
      wanted.insert(tok), any = true;
    }
    if (!any) {
      bool number = tok.find_first_not_of("0123456789") == std::string::npos;
      throw DataError(fmt::format(
          "--items: unknown item '{}' (expected Category/name or a category{})", tok,
          number ? fmt::format("; for the first {} items in dataset order, --limit {}", tok, tok)
                 : ""));
    }
  }
  for (const auto& it : items_)
    if (wanted.count(it.id())) out.push_back(&it);
  return out;
}

fs::path default_data_dir() {
  if (const char* env = std::getenv("RAR_DATA"); env && *env) return env;
  std::error_code ec;
  if (fs::exists("rar-data/main_data.json", ec)) return "rar-data";
  if (fs::exists("../shared/ikea-manual/parts", ec)) return "../shared/ikea-manual";
  return "rar-data";
}

}  // namespace rar
