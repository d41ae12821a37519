#include "rar/parse.hpp"

#include <cctype>
#include <cmath>
#include <nlohmann/json.hpp>
#include <optional>
#include <vector>

namespace rar {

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

}  // namespace

std::optional<std::string_view> first_json_object(std::string_view text) {
  for (std::size_t pos = text.find('{'); pos != std::string_view::npos;
       pos = text.find('{', pos + 1)) {
    const std::size_t len = balanced_json_length(text, pos);
    if (len == 0) continue;
    const std::string_view candidate = text.substr(pos, len);
    const json j = json::parse(candidate, nullptr, /*allow_exceptions=*/false);
    if (!j.is_discarded() && j.is_object()) return candidate;
  }
  return std::nullopt;
}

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

}  // namespace rar
