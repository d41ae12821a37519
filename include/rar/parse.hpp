// Turning a model's answer into a validated connection set.
//
// Models are asked for {"connections": [{"part1": i, "part2": j}, ...]} but do not always
// comply, so parse_connections tries, in order, and stops at the first that yields a
// connection list:
//   strict     the whole answer is that JSON document
//   fenced     a ```json fenced code block holds it
//   balanced   the first balanced {...} object in the text that holds it
//   partial    a {"connections": [...] document that never closes (an answer cut at the
//              token limit): the entries that are complete before the cut
//   prose      pairs written in words: "part_3 and part_5", "(part_1, part_2)", ...
// The pairs found are checked against the item's part count with rar::validate_prediction:
// out-of-range ids, self-loops and duplicates are dropped and counted.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "rar/metrics.hpp"

namespace rar {

enum class ParseStrategy { kStrict, kFenced, kBalanced, kPartial, kProse, kNone };

// "strict", "fenced", "balanced", "partial", "prose", "none" (as written in results files).
std::string to_string(ParseStrategy s);

struct ParseResult {
  ParseStrategy strategy = ParseStrategy::kNone;
  Prediction prediction;      // validated, normalized edges + counts of what was dropped
  int malformed_entries = 0;  // list entries that were not a pair of part ids
  std::string error;          // why nothing could be parsed (strategy kNone)

  bool ok() const { return strategy != ParseStrategy::kNone; }
  // True when only the complete entries of a cut document were recovered.
  bool partial() const { return strategy == ParseStrategy::kPartial; }
  // True when the answer was not the strict document the prompt asked for.
  bool needed_fallback() const { return ok() && strategy != ParseStrategy::kStrict; }
};

// A reply that should be one JSON object holding at least one of `keys` (the closed loop's
// {"next_part": K, "done": false}), read by parse_connections' strategies in the same order
// (prose excepted: a part named in words is not read as a choice):
//   strict     the whole reply is such an object
//   fenced     a ``` fenced block holds one
//   balanced   the first balanced {...} in the text that is a JSON object holding a key;
//              braces inside JSON strings do not count, and a candidate that balances but
//              does not parse is skipped ({"note": "}", "next_part": 3} is found whole)
//   partial    an object cut before it closes (a reply cut at the token limit): the members
//              complete before the cut, when one of them is a key ({"done": true, or
//              {"next_part": 12, "do); a bare value that reaches the end of the text may
//              itself be cut ("1" of "12", "tr" of "true") and is not taken
struct ObjectAnswer {
  ParseStrategy strategy = ParseStrategy::kNone;
  std::string object;  // the object's JSON text; of a cut one, its complete members, closed
  std::string error;   // why none was found (strategy kNone)
  bool ok() const { return strategy != ParseStrategy::kNone; }
};
// Never throws.
ObjectAnswer parse_object_answer(std::string_view text, const std::vector<std::string>& keys);

// The contents of each ``` fenced block of `text`, in order (the info string, e.g. "json",
// skipped), and the length of the balanced {...} object or [...] list starting at
// text[start] (JSON strings and escapes honoured; 0 when it never closes): the scans of the
// fenced and balanced strategies, shared with the tree answer parser (rar/tree.hpp).
std::vector<std::string_view> fenced_code_blocks(std::string_view text);
std::size_t balanced_json_length(std::string_view text, std::size_t start);

// Parses `text` for item `item_id` with `parts_ct` parts. Never throws.
// An answer that is a valid document with an empty list parses (to no edges).
ParseResult parse_connections(std::string_view text, const std::string& item_id, int parts_ct);

}  // namespace rar
