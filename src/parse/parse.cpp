#include "rar/parse.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

namespace rar {
namespace {

using json = nlohmann::json;
using Pairs = std::vector<std::pair<long, long>>;

struct Extracted {
  Pairs pairs;
  int malformed = 0;
};

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

// A part id as a model writes it: 3, 3.0, "3", "part_3", "Part 3", "part3".
std::optional<long> part_id(const json& v) {
  if (v.is_number_integer()) return v.get<long>();
  if (v.is_number_float()) {
    double d = v.get<double>();
    if (std::isfinite(d) && d == std::floor(d) && std::fabs(d) < 1e9) return static_cast<long>(d);
    return std::nullopt;
  }
  if (!v.is_string()) return std::nullopt;
  std::string s = lower(trim(v.get<std::string>()));
  std::string_view rest = s;
  if (rest.substr(0, 4) == "part") {
    rest.remove_prefix(4);
    if (!rest.empty() && (rest.front() == '_' || rest.front() == ' ')) rest.remove_prefix(1);
  }
  if (rest.empty() || rest.size() > 9) return std::nullopt;
  bool negative = rest.front() == '-';
  if (negative) rest.remove_prefix(1);
  if (rest.empty()) return std::nullopt;
  long value = 0;
  for (char c : rest) {
    if (!std::isdigit(static_cast<unsigned char>(c))) return std::nullopt;
    value = value * 10 + (c - '0');
  }
  return negative ? -value : value;
}

// The pairs of a {"connections": [...]} document; nullopt when it is not one.
// Entries may be {"part1": i, "part2": j} or [i, j]; anything else counts as malformed.
std::optional<Extracted> extract(const json& doc) {
  if (!doc.is_object()) return std::nullopt;
  auto it = doc.find("connections");
  if (it == doc.end() || !it->is_array()) return std::nullopt;
  Extracted out;
  for (const json& entry : *it) {
    std::optional<long> a, b;
    if (entry.is_object() && entry.contains("part1") && entry.contains("part2")) {
      a = part_id(entry["part1"]);
      b = part_id(entry["part2"]);
    } else if (entry.is_array() && entry.size() == 2) {
      a = part_id(entry[0]);
      b = part_id(entry[1]);
    }
    if (a && b)
      out.pairs.emplace_back(*a, *b);
    else
      ++out.malformed;
  }
  return out;
}

std::optional<Extracted> extract_text(std::string_view text) {
  json doc = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) return std::nullopt;
  return extract(doc);
}

}  // namespace

// Contents of each ``` fenced block, in order (the info string, e.g. "json", is skipped).
std::vector<std::string_view> fenced_code_blocks(std::string_view text) {
  std::vector<std::string_view> blocks;
  std::size_t pos = 0;
  while (true) {
    std::size_t open = text.find("```", pos);
    if (open == std::string_view::npos) break;
    std::size_t line_end = text.find('\n', open + 3);
    if (line_end == std::string_view::npos) break;
    std::size_t close = text.find("```", line_end + 1);
    if (close == std::string_view::npos) break;
    blocks.push_back(text.substr(line_end + 1, close - line_end - 1));
    pos = close + 3;
  }
  return blocks;
}

// Length of the balanced {...} object (or [...] list) starting at text[start], honouring
// JSON strings and escapes; 0 when it never closes.
std::size_t balanced_json_length(std::string_view text, std::size_t start) {
  int depth = 0;
  bool in_string = false, escaped = false;
  for (std::size_t i = start; i < text.size(); ++i) {
    char c = text[i];
    if (in_string) {
      if (escaped)
        escaped = false;
      else if (c == '\\')
        escaped = true;
      else if (c == '"')
        in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    if (c == '{' || c == '[') ++depth;
    if ((c == '}' || c == ']') && --depth == 0) return i - start + 1;
  }
  return 0;
}

namespace {

std::optional<Extracted> first_balanced(std::string_view text) {
  for (std::size_t pos = text.find('{'); pos != std::string_view::npos;
       pos = text.find('{', pos + 1)) {
    std::size_t len = balanced_json_length(text, pos);
    if (len == 0) continue;
    if (auto found = extract_text(text.substr(pos, len))) return found;
  }
  return std::nullopt;
}

// The complete entries of a {"connections": [ ... document that is cut before it closes,
// as a model's answer is when it hits the token limit: each entry ({...} or [...]) that
// closes before the cut is kept; the entry the cut falls in is dropped. nullopt when the
// text holds no such opening or no complete entry.
std::optional<Extracted> cut_document(std::string_view text) {
  std::size_t key = text.find("\"connections\"");
  if (key == std::string_view::npos) return std::nullopt;
  std::size_t pos = key + 13;
  auto skip_space = [&] {
    while (pos < text.size() && std::isspace(static_cast<unsigned char>(text[pos]))) ++pos;
  };
  skip_space();
  if (pos >= text.size() || text[pos] != ':') return std::nullopt;
  ++pos;
  skip_space();
  if (pos >= text.size() || text[pos] != '[') return std::nullopt;
  ++pos;
  json entries = json::array();
  while (true) {
    skip_space();
    if (pos < text.size() && text[pos] == ',') {
      ++pos;
      continue;
    }
    if (pos >= text.size() || (text[pos] != '{' && text[pos] != '[')) break;
    std::size_t len = balanced_json_length(text, pos);
    if (len == 0) break;  // the cut falls inside this entry
    json entry = json::parse(text.substr(pos, len), nullptr, /*allow_exceptions=*/false);
    if (entry.is_discarded()) break;
    entries.push_back(std::move(entry));
    pos += len;
  }
  if (entries.empty()) return std::nullopt;
  return extract(json{{"connections", std::move(entries)}});
}

// A mention of a part in prose: "part_3", "part 3", "part3", "Part_3".
struct Mention {
  std::size_t begin, end;
  long id;
};

std::vector<Mention> mentions(const std::string& low) {
  std::vector<Mention> out;
  for (std::size_t pos = low.find("part"); pos != std::string::npos;
       pos = low.find("part", pos + 1)) {
    if (pos > 0 && std::isalnum(static_cast<unsigned char>(low[pos - 1]))) continue;
    std::size_t i = pos + 4;
    if (i < low.size() && (low[i] == '_' || low[i] == ' ')) ++i;
    std::size_t digits = i;
    long id = 0;
    while (i < low.size() && std::isdigit(static_cast<unsigned char>(low[i])) && i - digits < 9)
      id = id * 10 + (low[i++] - '0');
    if (i == digits) continue;
    out.push_back({pos, i, id});
  }
  return out;
}

// Words a model puts between the two parts of a connection.
bool is_connector(std::string_view between) {
  static const char* kConnectors[] = {"and",
                                      "&",
                                      "-",
                                      "--",
                                      "\xe2\x80\x93",
                                      "\xe2\x80\x94",
                                      "to",
                                      "with",
                                      "<->",
                                      "->",
                                      "<-",
                                      "\xe2\x86\x94",
                                      "+",
                                      "connects to",
                                      "connects with",
                                      "is connected to",
                                      "connected to",
                                      "attaches to",
                                      "is attached to",
                                      "attached to",
                                      "joins",
                                      "joins with",
                                      "is joined to"};
  std::string_view t = trim(between);
  for (const char* c : kConnectors)
    if (t == c) return true;
  return false;
}

// "(part_1, part_2)": a comma only counts inside parentheses, so that plain lists of
// parts ("part_0, part_1 and part_2 are legs") are not read as connections.
bool is_tuple(const std::string& low, const Mention& a, const Mention& b) {
  std::string_view between = trim(std::string_view(low).substr(a.end, b.begin - a.end));
  if (between != ",") return false;
  std::string_view before = trim(std::string_view(low).substr(0, a.begin));
  std::string_view after = trim(std::string_view(low).substr(b.end));
  return !before.empty() && before.back() == '(' && !after.empty() && after.front() == ')';
}

std::optional<Extracted> prose_pairs(std::string_view text) {
  std::string low = lower(text);
  std::vector<Mention> found = mentions(low);
  Extracted out;
  for (std::size_t i = 0; i + 1 < found.size(); ++i) {
    const Mention& a = found[i];
    const Mention& b = found[i + 1];
    std::string_view between = std::string_view(low).substr(a.end, b.begin - a.end);
    if (is_connector(between) || is_tuple(low, a, b)) {
      out.pairs.emplace_back(a.id, b.id);
      ++i;  // a mention belongs to one pair
    }
  }
  if (out.pairs.empty()) return std::nullopt;
  return out;
}

// Length of the JSON string starting at text[start] (a '"'), escapes honoured; 0 when it
// never closes.
std::size_t string_length(std::string_view text, std::size_t start) {
  bool escaped = false;
  for (std::size_t i = start + 1; i < text.size(); ++i) {
    const char c = text[i];
    if (escaped)
      escaped = false;
    else if (c == '\\')
      escaped = true;
    else if (c == '"')
      return i - start + 1;
  }
  return 0;
}

bool holds_key(const json& j, const std::vector<std::string>& keys) {
  if (!j.is_object()) return false;
  return std::any_of(keys.begin(), keys.end(), [&](const std::string& k) { return j.contains(k); });
}

// `text` as a JSON object holding one of `keys`, or none.
std::optional<json> keyed_object(std::string_view text, const std::vector<std::string>& keys) {
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !holds_key(j, keys)) return std::nullopt;
  return j;
}

// The members of the object opened at text[open] that are complete before the text ends
// (an object cut at the token limit), as the connections' cut_document keeps the complete
// entries of a cut list. A bare value (number, true, false, null) that runs to the end of
// the text may be cut itself and is not kept.
json cut_object_members(std::string_view text, std::size_t open) {
  json out = json::object();
  std::size_t pos = open + 1;
  auto skip_space = [&] {
    while (pos < text.size() && std::isspace(static_cast<unsigned char>(text[pos]))) ++pos;
  };
  while (true) {
    skip_space();
    if (pos >= text.size() || text[pos] != '"') break;
    const std::size_t key_len = string_length(text, pos);
    if (key_len == 0) break;
    const json key = json::parse(text.substr(pos, key_len), nullptr, /*allow_exceptions=*/false);
    if (key.is_discarded()) break;
    pos += key_len;
    skip_space();
    if (pos >= text.size() || text[pos] != ':') break;
    ++pos;
    skip_space();
    if (pos >= text.size()) break;
    std::size_t len = 0;
    if (text[pos] == '{' || text[pos] == '[') {
      len = balanced_json_length(text, pos);
    } else if (text[pos] == '"') {
      len = string_length(text, pos);
    } else {
      std::size_t end = pos;
      while (end < text.size() && text[end] != ',' && text[end] != '}' &&
             !std::isspace(static_cast<unsigned char>(text[end])))
        ++end;
      if (end < text.size()) len = end - pos;
    }
    if (len == 0) break;
    json value = json::parse(text.substr(pos, len), nullptr, /*allow_exceptions=*/false);
    if (value.is_discarded()) break;
    out[key.get<std::string>()] = std::move(value);
    pos += len;
    skip_space();
    if (pos >= text.size() || text[pos] != ',') break;
    ++pos;
  }
  return out;
}

}  // namespace

std::string to_string(ParseStrategy s) {
  switch (s) {
    case ParseStrategy::kStrict:
      return "strict";
    case ParseStrategy::kFenced:
      return "fenced";
    case ParseStrategy::kBalanced:
      return "balanced";
    case ParseStrategy::kPartial:
      return "partial";
    case ParseStrategy::kProse:
      return "prose";
    case ParseStrategy::kNone:
      break;
  }
  return "none";
}

ParseResult parse_connections(std::string_view text, const std::string& item_id, int parts_ct) {
  ParseResult result;
  std::optional<Extracted> found = extract_text(trim(text));
  if (found) {
    result.strategy = ParseStrategy::kStrict;
  } else {
    for (std::string_view block : fenced_code_blocks(text))
      if ((found = extract_text(trim(block)))) break;
    if (found) result.strategy = ParseStrategy::kFenced;
  }
  if (!found && (found = first_balanced(text))) result.strategy = ParseStrategy::kBalanced;
  if (!found && (found = cut_document(text))) result.strategy = ParseStrategy::kPartial;
  if (!found && (found = prose_pairs(text))) result.strategy = ParseStrategy::kProse;
  if (!found) {
    result.error = trim(text).empty()
                       ? "empty answer"
                       : "no {\"connections\": [...]} object and no part pairs in the answer";
    result.prediction.item = item_id;
    return result;
  }
  result.malformed_entries = found->malformed;
  result.prediction =
      validate_prediction(RawPrediction{item_id, std::move(found->pairs)}, parts_ct);
  return result;
}

ObjectAnswer parse_object_answer(std::string_view text, const std::vector<std::string>& keys) {
  ObjectAnswer result;
  auto take = [&](const json& j, ParseStrategy strategy) {
    result.strategy = strategy;
    result.object = j.dump();
    return result;
  };
  if (auto j = keyed_object(trim(text), keys)) return take(*j, ParseStrategy::kStrict);
  for (std::string_view block : fenced_code_blocks(text))
    if (auto j = keyed_object(trim(block), keys)) return take(*j, ParseStrategy::kFenced);
  for (std::size_t pos = text.find('{'); pos != std::string_view::npos;
       pos = text.find('{', pos + 1)) {
    const std::size_t len = balanced_json_length(text, pos);
    if (len == 0) continue;
    if (auto j = keyed_object(text.substr(pos, len), keys))
      return take(*j, ParseStrategy::kBalanced);
  }
  for (std::size_t pos = text.find('{'); pos != std::string_view::npos;
       pos = text.find('{', pos + 1)) {
    if (balanced_json_length(text, pos) != 0) continue;  // it closes: not cut
    const json members = cut_object_members(text, pos);
    if (holds_key(members, keys)) return take(members, ParseStrategy::kPartial);
  }
  std::string names;
  for (std::size_t i = 0; i < keys.size(); ++i)
    names += (i == 0 ? "\"" : i + 1 == keys.size() ? " or \"" : ", \"") + keys[i] + "\"";
  result.error =
      trim(text).empty() ? "empty answer" : "the reply holds no JSON object with " + names;
  return result;
}

}  // namespace rar
