// The tree stage: type, JSON, validation, canonical forms and the tree metrics on small
// fixtures whose values are worked out by hand (docs/METRICS.md, "Assembly trees").
#include "rar/tree.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "support.hpp"

namespace rar {
namespace {
using nlohmann::json;

TreeNode T(const char* text) { return tree_from_json(json::parse(text), "test"); }

// One item with the given tree, and optionally geometric_equivalence_relation.
Item item(int n, const char* tree, const char* equivalence = nullptr) {
  std::string j = std::string("[{\"category\": \"Chair\", \"name\": \"x\", \"parts_ct\": ") +
                  std::to_string(n) + ", \"assembly_tree\": " + tree +
                  ", \"connection_relation\": [[0, 1]]" +
                  (equivalence ? std::string(", \"geometric_equivalence_relation\": ") + equivalence
                               : std::string()) +
                  "}]";
  return Dataset::parse(j, "fixture.json").items().at(0);
}

TEST(TreeJson, RoundTripsAndNamesWhereItFails) {
  EXPECT_EQ(tree_to_string(T("[[0, 1], [2, [3, 4]]]")), "[[0,1],[2,[3,4]]]");
  try {
    T("[[0, 1], [2, \"3\"]]");
    FAIL() << "a string leaf was accepted";
  } catch (const DataError& e) {
    EXPECT_NE(
        std::string(e.what()).find("test: tree[1][1]: expected a part id or a list, got a string"),
        std::string::npos)
        << e.what();
  }
  EXPECT_THROW(T("[0, 1.5]"), DataError);
  EXPECT_THROW(T("{\"tree\": [0, 1]}"), DataError);
}

TEST(TreeCheck, ReportsMissingRepeatedOutOfRangeAndEmptyWithoutRepairing) {
  const TreeCheck ok = check_tree(T("[[0, 1], 2]"), 3);
  EXPECT_TRUE(ok.valid());
  EXPECT_EQ(ok.describe(), "");
  const TreeCheck bad = check_tree(T("[[0, 0], [7, -1], []]"), 3);
  EXPECT_FALSE(bad.valid());
  EXPECT_EQ(bad.missing, (std::vector<int>{1, 2}));
  EXPECT_EQ(bad.repeated, (std::vector<int>{0}));
  EXPECT_EQ(bad.out_of_range, (std::vector<long>{-1, 7}));
  EXPECT_EQ(bad.empty_nodes, 1);
  EXPECT_EQ(bad.describe(), "missing 1, 2; repeated 0; out of range -1, 7; 1 empty sub-assemblies");
}

TEST(TreeCanonical, IgnoresChildOrderAndOneChildNodes) {
  EXPECT_EQ(canonical_form(T("[[0, 1], [2, [3, 4]]]")), canonical_form(T("[[[4, 3], 2], [1, 0]]")));
  EXPECT_EQ(canonical_form(T("[[[0, 1], 2]]")), canonical_form(T("[2, [1, 0]]")));
  EXPECT_EQ(canonical_form(T("[[0, [1]], 2]")), canonical_form(T("[[0, 1], 2]")));
  EXPECT_NE(canonical_form(T("[[0, 1], 2]")), canonical_form(T("[[0, 2], 1]")));
  EXPECT_NE(canonical_form(T("[[0, 1], 2]")), canonical_form(T("[0, 1, 2]")));
  // Relabelled by class {0, 1}: swapping 0 and 1 is the same; swapping 0 and 2 is not.
  const std::vector<int> cls{0, 0, 2};
  EXPECT_EQ(canonical_form(T("[[0, 2], 1]"), cls), canonical_form(T("[[1, 2], 0]"), cls));
  EXPECT_NE(canonical_form(T("[[0, 1], 2]"), cls), canonical_form(T("[[1, 2], 0]"), cls));
}

TEST(TreeClasses, OfficialFieldIsReadAndCompositeKeysAreSubAssemblies) {
  const Item it =
      item(5, "[[0, 1], [2, 3], 4]", R"({"0": ["1"], "2": ["3"], "1": ["0"], "0,1": ["2,3"]})");
  const PartClasses c = official_classes(it);
  EXPECT_EQ(c.source, "official");
  EXPECT_EQ(c.class_of, (std::vector<int>{0, 0, 2, 2, 4}));
  EXPECT_EQ(c.groups(), (std::vector<std::vector<int>>{{0, 1}, {2, 3}}));
  EXPECT_EQ(item_classes(it, nullptr).class_of, c.class_of);
  try {
    official_classes(item(3, "[0, 1, 2]", R"({"0": ["5"]})"));
    FAIL();
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find(
                  "Chair/x: field 'geometric_equivalence_relation'.0: part id 5 outside [0, 3)"),
              std::string::npos)
        << e.what();
  }
}

TEST(TreeMetrics, GroundTruthScoresFullMarksAndAReorderedCopyToo) {
  const Item it = item(6, "[[[0, 1], 2], [3, 4], 5]");
  for (const char* pred : {"[[[0, 1], 2], [3, 4], 5]", "[[5, [4, 3], [2, [1, 0]]]]"}) {
    const TreeNode p = T(pred);
    const TreeScore s = score_tree(it, &p, identity_classes(6));
    for (const auto& m : tree_metric_table())
      EXPECT_EQ(m.item_value(s), 1.0) << pred << " " << m.key;
  }
}

TEST(TreeMetrics, SwappingIdenticalPartsKeepsOnlyTheClassMetrics) {
  // Parts 1 and 3 are identical (legs, say); the prediction swaps them.
  const Item it = item(5, "[[0, 1], [2, 3], 4]", R"({"1": ["3"]})");
  const TreeNode p = T("[[0, 3], [2, 1], 4]");
  const TreeScore s = score_tree(it, &p, item_classes(it, nullptr));
  EXPECT_TRUE(s.valid);
  EXPECT_FALSE(s.exact);
  EXPECT_TRUE(s.exact_classes);
  EXPECT_EQ(s.subassembly_f1, 0.0);  // {0,3}, {1,2} against {0,1}, {2,3}
  EXPECT_EQ(s.subassembly_f1_classes, 1.0);
  EXPECT_TRUE(s.classes_max_proven);
  // Swapping parts that are not identical breaks both.
  const TreeNode q = T("[[0, 4], [2, 3], 1]");
  const TreeScore t = score_tree(it, &q, item_classes(it, nullptr));
  EXPECT_FALSE(t.exact_classes);
  EXPECT_DOUBLE_EQ(t.subassembly_f1, 0.5);  // {2,3} of 2 predicted, of 2 true
}

TEST(TreeMetrics, RepeatedPartIsInvalidAndFailsEveryExactMetric) {
  const Item it = item(3, "[[0, 1], 2]");
  const TreeNode p = T("[[0, 1], 2, 2]");
  const TreeScore s = score_tree(it, &p, identity_classes(3));
  EXPECT_FALSE(s.valid);
  EXPECT_FALSE(s.exact);
  EXPECT_FALSE(s.exact_classes);
  EXPECT_EQ(s.check.repeated, (std::vector<int>{2}));
  // Its sub-assembly {0,1} is still right (scored as given), and its root {0,1,2,2} is not.
  EXPECT_EQ(s.subassembly_f1, 1.0);
  EXPECT_DOUBLE_EQ(s.children_set_precision, 0.5);
  EXPECT_DOUBLE_EQ(s.children_set_recall, 0.5);
  // The only triple (0,1,2) has part 2 twice: no agreement.
  EXPECT_EQ(s.triplets, 0.0);
}

TEST(TreeMetrics, FlatTreeByHand) {
  // Truth [[0,1],[2,3],4]: inner nodes {0,1}, {2,3} and the root; the flat tree has the root only.
  const Item it = item(5, "[[0, 1], [2, 3], 4]");
  const TreeNode flat = flat_tree(5);
  const TreeScore s = score_tree(it, &flat, identity_classes(5));
  EXPECT_TRUE(s.valid);
  // Sub-assemblies other than the root: none predicted, two true -> P = 0, R = 0, F1 = 0.
  EXPECT_EQ(s.subassembly_f1, 0.0);
  // children_set: the roots have the same part set but different inner children
  // ({} against {{0,1},{2,3}}): no node matches -> P = R = F1 = 0.
  EXPECT_EQ(s.children_set_f1, 0.0);
  // Triplets: 10 triples; the truth resolves those with a true pair and a third part from
  // elsewhere ({0,1,x}: 3, {2,3,x}: 3 = 6), the flat tree resolves none; the other 4
  // (0/1 with 2/3 with one more of them, or with 4: {0,2,4}, {0,3,4}, {1,2,4}, {1,3,4}) are
  // unresolved in both.
  EXPECT_DOUBLE_EQ(s.triplets, 4.0 / 10.0);
  // On a flat truth, the flat tree is right and F1 is 1 (both have no sub-assembly).
  const Item flat_item = item(4, "[0, 1, 2, 3]");
  const TreeNode f4 = flat_tree(4);
  const TreeScore t = score_tree(flat_item, &f4, identity_classes(4));
  EXPECT_TRUE(t.exact);
  EXPECT_EQ(t.subassembly_f1, 1.0);
  EXPECT_EQ(t.children_set_f1, 1.0);
}

TEST(TreeMetrics, ChildrenSetCountsNodesWithTheSamePartsAndInnerChildren) {
  // Truth: root{[0,1],[2,3]}, {0,1}, {2,3}; prediction: root{[0,1,2],3}, {0,1,2}{[0,1],2}, {0,1}.
  const TreeNode truth = T("[[0, 1], [2, 3], 4]");
  const TreeNode pred = T("[[[0, 1], 2], 3, 4]");
  const ChildrenSet cs = children_set(pred, truth);
  // Matched: {0,1} (no inner children in both). Root differs in inner children.
  EXPECT_DOUBLE_EQ(cs.precision, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(cs.recall, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(cs.f1, 1.0 / 3.0);
  double p = 0, r = 0;
  // Sub-assemblies: predicted {0,1}, {0,1,2}; true {0,1}, {2,3}: P = 1/2, R = 1/2.
  EXPECT_DOUBLE_EQ(subassembly_f1(pred, truth, &p, &r), 0.5);
  EXPECT_DOUBLE_EQ(p, 0.5);
  EXPECT_DOUBLE_EQ(r, 0.5);
}

TEST(TreeMetrics, TripletsGivePartialCreditForOneMisplacedPart) {
  // Truth ((0,1),(2,3)); prediction ((0,1,2),3)... only part 2 moved.
  const TreeNode truth = T("[[0, 1], [2, 3]]");
  const TreeNode pred = T("[[[0, 1], 2], 3]");
  // Triples: {0,1,2}: truth 01, pred 01 -> agree. {0,1,3}: 01/01 agree. {0,2,3}: truth 23,
  // pred 02 -> no. {1,2,3}: truth 23, pred 12 -> no.
  EXPECT_DOUBLE_EQ(triplet_agreement(pred, truth, 4), 0.5);
  EXPECT_DOUBLE_EQ(triplet_agreement(truth, truth, 4), 1.0);
  // A missing part: every triple holding it disagrees.
  EXPECT_DOUBLE_EQ(triplet_agreement(T("[[0, 1], 2]"), truth, 4), 1.0 / 4.0);
}

TEST(TreeMetrics, ClassMaxSearchAgreesWithEnumeration) {
  // Six identical parts in one class; the prediction pairs them differently.
  const TreeNode truth = T("[[0, 1], [2, 3], [4, 5], 6]");
  const TreeNode pred = T("[[0, 2], [1, 3, 4], 5, 6]");
  const std::vector<int> cls{0, 0, 0, 0, 0, 0, 6};
  bool proven_enum = false, proven_climb = true;
  const double e = subassembly_f1_max(pred, truth, cls, &proven_enum);
  const double h = subassembly_f1_max(pred, truth, cls, &proven_climb, 0);
  EXPECT_TRUE(proven_enum);
  // Best: {0,2} -> a true pair; {1,3,4} matches none: P = 1/2, R = 1/3, F1 = 0.4.
  EXPECT_DOUBLE_EQ(e, 0.4);
  EXPECT_LE(h, e);
  EXPECT_GE(h, subassembly_f1(pred, truth));
}

TEST(TreeMetrics, MissingPredictionScoresZero) {
  const Item it = item(2, "[0, 1]");
  const TreeScore s = score_tree(it, nullptr, identity_classes(2));
  EXPECT_TRUE(s.missing);
  for (const auto& m : tree_metric_table()) EXPECT_EQ(m.item_value(s), 0.0) << m.key;
}

TEST(TreeMetrics, Buckets) {
  EXPECT_EQ(manual2skill_bucket(2), "2-4");
  EXPECT_EQ(manual2skill_bucket(5), "5-6");
  EXPECT_EQ(manual2skill_bucket(8), "7-8");
  EXPECT_EQ(manual2skill_bucket(9), "9-19");
  EXPECT_EQ(manual2skill_bucket(19), "9-19");
}

TEST(TreeMetrics, WorkedExampleOfMetricsMd) {
  const Item it = item(5, "[[0, 1], [2, 3], 4]", R"({"1": ["3"]})");
  const TreeNode p = T("[[[0, 1], 2], 3, 4]");
  const TreeNode truth = tree_from_assembly(it.assembly_tree);
  EXPECT_EQ(canonical_form(truth), "((0,1),(2,3),4)");
  EXPECT_EQ(canonical_form(p), "(((0,1),2),3,4)");
  const PartClasses cls = item_classes(it, nullptr);
  EXPECT_EQ(canonical_form(truth, cls.class_of), "((0,1),(1,2),4)");
  EXPECT_EQ(canonical_form(p, cls.class_of), "(((0,1),2),1,4)");
  const TreeScore s = score_tree(it, &p, cls);
  EXPECT_TRUE(s.valid);
  EXPECT_FALSE(s.exact);
  EXPECT_FALSE(s.exact_classes);
  EXPECT_DOUBLE_EQ(s.subassembly_precision, 0.5);
  EXPECT_DOUBLE_EQ(s.subassembly_recall, 0.5);
  EXPECT_DOUBLE_EQ(s.subassembly_f1, 0.5);
  EXPECT_DOUBLE_EQ(s.subassembly_f1_classes, 0.5);
  EXPECT_DOUBLE_EQ(s.triplets, 0.5);
  EXPECT_DOUBLE_EQ(s.children_set_precision, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.children_set_recall, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.children_set_f1, 1.0 / 3.0);
}

TEST(TreeAnswer, ReadsWithTheConnectionParsersFallbacksAndNeverRepairs) {
  auto read = [](const char* text, int n = 4) { return parse_tree_answer(text, "Chair/x", n); };
  TreeAnswer a = read(R"({"tree": [[0, 1], [2, 3]]})");
  EXPECT_EQ(a.strategy, ParseStrategy::kStrict);
  EXPECT_EQ(tree_to_string(a.tree), "[[0,1],[2,3]]");
  EXPECT_TRUE(a.check.valid());
  a = read("Here it is:\n```json\n{\"tree\": [[0, 1], 2, 3]}\n```\nDone.");
  EXPECT_EQ(a.strategy, ParseStrategy::kFenced);
  EXPECT_EQ(tree_to_string(a.tree), "[[0,1],2,3]");
  a = read(R"(The plan {"note": "}"} then {"tree": [[3, 2], [1, 0]]} as asked.)");
  EXPECT_EQ(a.strategy, ParseStrategy::kBalanced);
  EXPECT_EQ(tree_to_string(a.tree), "[[3,2],[1,0]]");
  // Cut at the token limit inside "12": the ids before the cut, lists closed, 12 dropped.
  a = read(R"({"tree": [[0, 1], [2, [3, 12)");
  EXPECT_EQ(a.strategy, ParseStrategy::kPartial);
  EXPECT_EQ(tree_to_string(a.tree), "[[0,1],[2,[3]]]");
  a = read(R"({"tree": [[0, 1], [)");
  EXPECT_EQ(tree_to_string(a.tree), "[[0,1]]");  // the list the cut left empty goes
  EXPECT_EQ(a.check.missing, (std::vector<int>{2, 3}));
  // Repeated and out-of-range ids are kept and reported.
  a = read(R"({"tree": [[0, 1], [1, 7]]})");
  EXPECT_TRUE(a.ok());
  EXPECT_FALSE(a.check.valid());
  EXPECT_EQ(a.check.repeated, (std::vector<int>{1}));
  EXPECT_EQ(a.check.out_of_range, (std::vector<long>{7}));
  // Nothing to read, or leaves that are not ids: no tree, and why.
  a = read("I cannot see the manual.");
  EXPECT_FALSE(a.ok());
  EXPECT_NE(a.error.find("Chair/x: answer: no {\"tree\": [...]} document found"), std::string::npos)
      << a.error;
  a = read(R"({"tree": [["leg", 1], 2]})");
  EXPECT_FALSE(a.ok());
  EXPECT_NE(a.error.find("tree[0][0]: expected a part id or a list, got a string"),
            std::string::npos)
      << a.error;
}

TEST(TreeFloors, FlatChainAndTheHubDecompositionOfAGraph) {
  EXPECT_EQ(tree_to_string(flat_tree(3)), "[0,1,2]");
  EXPECT_EQ(tree_to_string(left_deep_chain(4)), "[[[0,1],2],3]");
  EXPECT_EQ(tree_to_string(left_deep_chain(2)), "[0,1]");
  // A star: the hub 0 joins three single parts.
  EXPECT_EQ(tree_to_string(tree_from_graph(4, {{0, 1}, {0, 2}, {0, 3}})), "[0,1,2,3]");
  // A path 0-1-2-3: hubs 1 (degree 2, the smaller id of 1 and 2), then 2 in {2, 3}.
  EXPECT_EQ(tree_to_string(tree_from_graph(4, {{0, 1}, {1, 2}, {2, 3}})), "[1,0,[2,3]]");
  // Two components: the root joins them.
  EXPECT_EQ(tree_to_string(tree_from_graph(4, {{0, 1}, {2, 3}})), "[[0,1],[2,3]]");
  // No edge at all: the flat tree.
  EXPECT_EQ(tree_to_string(tree_from_graph(3, {})), "[0,1,2]");
  for (int n = 1; n < 8; ++n) {
    EXPECT_TRUE(check_tree(left_deep_chain(n), n).valid()) << n;
    EXPECT_TRUE(check_tree(tree_from_graph(n, {{0, n - 1}}), n).valid()) << n;
  }
}

TEST(TreeDir, ReadsStringEncodedAndPlainTreesAndListsTheUnreadable) {
  test::TempDir tmp;
  const std::string j =
      R"([{"category": "Chair", "name": "a", "parts_ct": 3, "assembly_tree": [0, 1, 2], "connection_relation": []},
    {"category": "Chair", "name": "b", "parts_ct": 2, "assembly_tree": [0, 1], "connection_relation": []},
    {"category": "Desk", "name": "c", "parts_ct": 2, "assembly_tree": [0, 1], "connection_relation": []},
    {"category": "Desk", "name": "d", "parts_ct": 2, "assembly_tree": [0, 1], "connection_relation": []}])";
  const Dataset ds = Dataset::parse(j, "fixture.json");
  auto write = [&](const char* rel, const std::string& text) {
    std::filesystem::create_directories((tmp.path() / rel).parent_path());
    std::ofstream(tmp.path() / rel) << text;
  };
  write("Chair/a/tree.json", "\"[[[0, 1], 2]]\"");
  write("Chair/b/tree.json", "[1, 0]");
  write("Desk/c/tree.json", "[0, {\"x\": 1}]");
  const TreeDir d = read_tree_dir(tmp.path(), ds.select("all"));
  ASSERT_EQ(d.trees.size(), 2u);
  EXPECT_EQ(tree_to_string(d.trees.at("Chair/a")), "[[[0,1],2]]");
  EXPECT_EQ(tree_to_string(d.trees.at("Chair/b")), "[1,0]");
  ASSERT_EQ(d.unreadable.count("Desk/c"), 1u);
  EXPECT_NE(d.unreadable.at("Desk/c").find("tree[1]: expected a part id or a list, got an object"),
            std::string::npos)
      << d.unreadable.at("Desk/c");
  EXPECT_EQ(d.trees.count("Desk/d"), 0u);
  EXPECT_THROW(read_tree_dir(tmp.path() / "nope", ds.select("all")), DataError);
}

}  // namespace
}  // namespace rar
