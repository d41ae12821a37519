// A model's tree answer -> a tree, with the fallbacks of the connection parser (strict,
// fenced, balanced, partial); the tree is checked, never repaired.
#include <cctype>
#include <nlohmann/json.hpp>

#include "rar/parse.hpp"
#include "rar/tree.hpp"

namespace rar {
using nlohmann::json;

namespace {

// The tree of a {"tree": [...]} document (or of a bare list); nullopt when it is neither,
// `error` saying why when it is one whose leaves are not part ids.
std::optional<TreeNode> extract(const json& doc, const std::string& where, std::string& error) {
  const json* t = nullptr;
  if (doc.is_object()) {
    auto it = doc.find("tree");
    if (it == doc.end() || !it->is_array()) return std::nullopt;
    t = &*it;
  } else if (doc.is_array()) {
    t = &doc;
  } else {
    return std::nullopt;
  }
  try {
    return tree_from_json(*t, where);
  } catch (const DataError& e) {
    error = e.what();
    return std::nullopt;
  }
}

std::optional<TreeNode> extract_text(std::string_view text, const std::string& where,
                                     std::string& error) {
  json doc = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) return std::nullopt;
  return extract(doc, where, error);
}

// A {"tree": [ ... document cut before it closes: the ids complete before the cut, in their
// lists; a number the cut may have shortened (digits at the very end) is dropped, and lists
// left empty by the cut go. nullopt when there is no such opening or nothing before the cut.
std::optional<TreeNode> cut_document(std::string_view text) {
  const std::size_t key = text.find("\"tree\"");
  if (key == std::string_view::npos) return std::nullopt;
  std::size_t pos = key + 6;
  while (pos < text.size() && std::isspace(static_cast<unsigned char>(text[pos]))) ++pos;
  if (pos >= text.size() || text[pos] != ':') return std::nullopt;
  ++pos;
  while (pos < text.size() && std::isspace(static_cast<unsigned char>(text[pos]))) ++pos;
  if (pos >= text.size() || text[pos] != '[') return std::nullopt;
  std::vector<TreeNode> stack;
  for (; pos < text.size(); ++pos) {
    const char c = text[pos];
    if (c == '[') {
      stack.emplace_back();
    } else if (c == ']') {
      if (stack.size() == 1) return std::move(stack.back());  // the list closed, the object not
      TreeNode done = std::move(stack.back());
      stack.pop_back();
      stack.back().children.push_back(std::move(done));
    } else if (std::isdigit(static_cast<unsigned char>(c)) || c == '-') {
      std::size_t end = pos + 1;
      while (end < text.size() && std::isdigit(static_cast<unsigned char>(text[end]))) ++end;
      if (end == text.size()) break;  // the cut may fall inside this number
      const std::string digits(text.substr(pos, end - pos));
      if (digits == "-") return std::nullopt;
      stack.back().children.push_back(TreeNode::make_leaf(std::stol(digits)));
      pos = end - 1;
    } else if (c != ',' && !std::isspace(static_cast<unsigned char>(c))) {
      return std::nullopt;  // not a list of ids
    }
  }
  while (stack.size() > 1) {
    TreeNode done = std::move(stack.back());
    stack.pop_back();
    if (!done.children.empty()) stack.back().children.push_back(std::move(done));
  }
  if (stack.empty() || stack.back().children.empty()) return std::nullopt;
  return std::move(stack.back());
}

}  // namespace

TreeAnswer parse_tree_answer(std::string_view text, const std::string& item_id, int parts_ct) {
  TreeAnswer a;
  const std::string where = item_id + ": answer";
  auto done = [&](ParseStrategy s, TreeNode t) {
    a.strategy = s;
    a.tree = std::move(t);
    a.check = check_tree(a.tree, parts_ct);
    a.error.clear();
    return a;
  };
  std::string error;
  if (auto t = extract_text(text, where, error)) return done(ParseStrategy::kStrict, *t);
  for (std::string_view block : fenced_code_blocks(text))
    if (auto t = extract_text(block, where, error)) return done(ParseStrategy::kFenced, *t);
  for (std::size_t pos = text.find('{'); pos != std::string_view::npos;
       pos = text.find('{', pos + 1)) {
    const std::size_t len = balanced_json_length(text, pos);
    if (len == 0) continue;
    if (auto t = extract_text(text.substr(pos, len), where, error))
      return done(ParseStrategy::kBalanced, *t);
  }
  if (auto t = cut_document(text)) return done(ParseStrategy::kPartial, *t);
  a.error = error.empty() ? where + ": no {\"tree\": [...]} document found" : error;
  return a;
}

}  // namespace rar
