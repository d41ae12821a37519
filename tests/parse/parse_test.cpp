// parse_connections: each strategy on answers shaped like real model output, and the
// validation of what was found against the part count; parse_object_answer (the closed
// loop's {"next_part": K}) by the same strategies.
#include "rar/parse.hpp"

#include <gtest/gtest.h>

namespace rar {
namespace {

EdgeSet edges(std::string_view text, int n = 6) {
  return parse_connections(text, "Chair/test", n).prediction.edges;
}

TEST(Parse, StrictDocument) {
  ParseResult r = parse_connections(
      R"({"connections": [{"part1": 0, "part2": 1}, {"part1": 2, "part2": 1}]})", "Chair/a", 4);
  EXPECT_EQ(r.strategy, ParseStrategy::kStrict);
  EXPECT_FALSE(r.needed_fallback());
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 1}, {1, 2}}));
  EXPECT_EQ(r.prediction.item, "Chair/a");
}

TEST(Parse, StrictEmptyListIsAValidAnswer) {
  ParseResult r = parse_connections("  {\"connections\": []}\n", "Chair/a", 4);
  EXPECT_TRUE(r.ok());
  EXPECT_EQ(r.strategy, ParseStrategy::kStrict);
  EXPECT_TRUE(r.prediction.edges.empty());
}

TEST(Parse, FencedBlockAfterReasoning) {
  ParseResult r = parse_connections(
      "part_0 is the seat. Here is the answer:\n```json\n{\"connections\": [{\"part1\": 3, "
      "\"part2\": 0}]}\n```\nHope this helps.",
      "Chair/a", 4);
  EXPECT_EQ(r.strategy, ParseStrategy::kFenced);
  EXPECT_TRUE(r.needed_fallback());
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 3}}));
}

TEST(Parse, SkipsFencedBlocksThatAreNotTheDocument) {
  EXPECT_EQ(edges("```\nnot json\n```\n```json\n{\"connections\": [[1, 2]]}\n```"),
            (EdgeSet{{1, 2}}));
}

TEST(Parse, FirstBalancedObjectWithBracesInStrings) {
  ParseResult r = parse_connections(
      "Notes {not json} then {\"note\": \"a } brace\", \"connections\": [{\"part1\": \"part_4\", "
      "\"part2\": \"part_5\"}]} trailing {",
      "Chair/a", 6);
  EXPECT_EQ(r.strategy, ParseStrategy::kBalanced);
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{4, 5}}));
}

TEST(Parse, ProsePairs) {
  ParseResult r = parse_connections(
      "The legs part_3 and part_5 connect. Also Part 1 connects to part_2, and (part_0, part_4).",
      "Chair/a", 6);
  EXPECT_EQ(r.strategy, ParseStrategy::kProse);
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 4}, {1, 2}, {3, 5}}));
}

TEST(Parse, ProseListOfPartsIsNotAConnection) {
  ParseResult r = parse_connections("part_0, part_1, part_2 are the legs.", "Chair/a", 6);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.strategy, ParseStrategy::kNone);
  EXPECT_FALSE(r.error.empty());
}

TEST(Parse, ValidatesAgainstPartCount) {
  ParseResult r = parse_connections(
      R"({"connections": [[0, 1], [1, 0], [2, 2], [0, 9], [-1, 2], [1, 3], {"part1": 1}]})",
      "Chair/a", 4);
  EXPECT_EQ(r.strategy, ParseStrategy::kStrict);
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 1}, {1, 3}}));
  EXPECT_EQ(r.prediction.duplicates, 1);
  EXPECT_EQ(r.prediction.self_loops, 1);
  EXPECT_EQ(r.prediction.out_of_range, 2);
  EXPECT_EQ(r.malformed_entries, 1);
}

TEST(Parse, IdsAsStringsAndIntegralFloats) {
  EXPECT_EQ(edges(R"({"connections": [{"part1": "2", "part2": 3.0}, {"part1": "Part 4",
                 "part2": "part5"}]})"),
            (EdgeSet{{2, 3}, {4, 5}}));
  // 1.5 is not a part id.
  ParseResult r = parse_connections(R"({"connections": [[1.5, 2]]})", "Chair/a", 4);
  EXPECT_EQ(r.malformed_entries, 1);
  EXPECT_TRUE(r.prediction.edges.empty());
}

// An answer cut at the token limit: the entries that closed before the cut are kept, the
// one the cut falls in is not, and a brace inside a string does not count.
TEST(Parse, CutDocumentKeepsTheCompleteEntries) {
  ParseResult r = parse_connections(
      R"({"connections": [{"part1": 0, "part2": 1}, [2, 3] , {"part1": "p}", "part2": 9}, )"
      R"({"part1": 4, "pa)",
      "Chair/a", 6);
  EXPECT_EQ(r.strategy, ParseStrategy::kPartial);
  EXPECT_TRUE(r.partial());
  EXPECT_TRUE(r.needed_fallback());
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 1}, {2, 3}}));
  EXPECT_EQ(r.malformed_entries, 1);  // the entry with "p}" as a part id

  // Cut inside the first entry: nothing complete, and the JSON keys are not read as prose.
  ParseResult none = parse_connections(R"({"connections": [{"part1": 0, "part2)", "Chair/a", 6);
  EXPECT_FALSE(none.ok());
  // A complete document is never "partial".
  EXPECT_EQ(parse_connections(R"({"connections": [[0, 1]]})", "Chair/a", 6).strategy,
            ParseStrategy::kStrict);
  EXPECT_EQ(to_string(ParseStrategy::kPartial), "partial");
}

TEST(Parse, NothingUsable) {
  for (std::string_view text : {"", "   ", "<html><body>502 Bad Gateway</body></html>",
                                "{\"connections\": [", "{\"edges\": [[0, 1]]}"}) {
    ParseResult r = parse_connections(text, "Chair/a", 4);
    EXPECT_FALSE(r.ok()) << text;
    EXPECT_FALSE(r.error.empty()) << text;
  }
}

TEST(Parse, TruncatedDocumentKeepsWhatClosedBeforeTheCut) {
  // finish_reason "length" cuts the JSON: the entry written before the cut is recovered,
  // the one the cut falls in is not made up.
  ParseResult r =
      parse_connections(R"({"connections": [{"part1": 0, "part2": 1}, {"part1)", "Chair/a", 4);
  EXPECT_EQ(r.strategy, ParseStrategy::kPartial);
  EXPECT_EQ(r.prediction.edges, (EdgeSet{{0, 1}}));
}

// An object answer (the closed loop's): the strategies of parse_connections, in its order,
// each giving the object found as JSON text.
TEST(ParseObjectAnswer, EachStrategyInOrder) {
  const std::vector<std::string> keys{"next_part", "done"};
  auto read = [&](std::string_view t) { return parse_object_answer(t, keys); };
  ObjectAnswer a = read(" {\"next_part\": 3, \"done\": false}\n");
  EXPECT_EQ(a.strategy, ParseStrategy::kStrict);
  EXPECT_EQ(a.object, R"({"done":false,"next_part":3})");
  a = read("Sure.\n```json\n{\"next_part\": \"part_12\"}\n```\nthen {\"done\": true}");
  EXPECT_EQ(a.strategy, ParseStrategy::kFenced);
  EXPECT_EQ(a.object, R"({"next_part":"part_12"})");
  // The first balanced object that parses and holds a key; braces in strings do not count,
  // and an object without a key is passed over.
  a = read(
      R"(see {braces} and {"k": "}"} then {"why": "its } peg", "next_part": 4} and {"done": true})");
  EXPECT_EQ(a.strategy, ParseStrategy::kBalanced);
  EXPECT_EQ(a.object, R"({"next_part":4,"why":"its } peg"})");
  a = read(R"(outer {not json {"done": true}})");
  EXPECT_EQ(a.strategy, ParseStrategy::kBalanced);
  EXPECT_EQ(a.object, R"({"done":true})");
  a = read(R"({"s": "a \" { b", "n": [1, {"x": 2}], "next_part": 1})");
  EXPECT_EQ(a.strategy, ParseStrategy::kStrict);
  EXPECT_EQ(a.object, R"({"n":[1,{"x":2}],"next_part":1,"s":"a \" { b"})");
}

// A reply cut at the token limit: the members it completed, when one is a key; a bare value
// that reaches the end of the text may be cut itself and is not taken.
TEST(ParseObjectAnswer, CutReplyKeepsTheMembersItCompleted) {
  const std::vector<std::string> keys{"next_part", "done"};
  auto read = [&](std::string_view t) { return parse_object_answer(t, keys); };
  ObjectAnswer a = read("{\"done\"\n\n  \t\t\t:\n  true,");
  EXPECT_EQ(a.strategy, ParseStrategy::kPartial);
  EXPECT_EQ(a.object, R"({"done":true})");
  a = read("{\"why\": {\"a\": [1, 2]}, \"next_part\" : 12,\n \"do");
  EXPECT_EQ(a.strategy, ParseStrategy::kPartial);
  EXPECT_EQ(a.object, R"({"next_part":12,"why":{"a":[1,2]}})");
  a = read("```json\n{\"next_part\": \"leg\",");
  EXPECT_EQ(a.strategy, ParseStrategy::kPartial);
  EXPECT_EQ(a.object, R"({"next_part":"leg"})");
  for (std::string_view cut :
       {"{\"next_part\": 1", "{\"done\": tr", "{\"next_part\": \"le", "{\"next_part\"",
        "{\"why\": \"a { hole\", \"next_part\": 5", "{\"note\": 1,"}) {
    a = read(cut);
    EXPECT_EQ(a.strategy, ParseStrategy::kNone) << cut << " -> " << a.object;
    EXPECT_EQ(a.error, R"(the reply holds no JSON object with "next_part" or "done")") << cut;
  }
}

TEST(ParseObjectAnswer, NothingUsable) {
  const std::vector<std::string> keys{"next_part", "done"};
  EXPECT_EQ(parse_object_answer("  ", keys).error, "empty answer");
  for (std::string_view t : {"part 3 please", "no object [1, 2]", R"({"part": 2})",
                             R"({"never": "closes")", "{{{{", "\"next_part\": 3"}) {
    const ObjectAnswer a = parse_object_answer(t, keys);
    EXPECT_FALSE(a.ok()) << t;
    EXPECT_TRUE(a.object.empty()) << t;
    EXPECT_NE(a.error.find("holds no JSON object"), std::string::npos) << t;
  }
}

TEST(Parse, StrategyNames) {
  EXPECT_EQ(to_string(ParseStrategy::kStrict), "strict");
  EXPECT_EQ(to_string(ParseStrategy::kFenced), "fenced");
  EXPECT_EQ(to_string(ParseStrategy::kBalanced), "balanced");
  EXPECT_EQ(to_string(ParseStrategy::kPartial), "partial");
  EXPECT_EQ(to_string(ParseStrategy::kProse), "prose");
  EXPECT_EQ(to_string(ParseStrategy::kNone), "none");
}

}  // namespace
}  // namespace rar
