// Plans and whole episodes: the order rule, plan files, outcomes on real items,
// determinism, and the CLI.
#include <gtest/gtest.h>

#include <fstream>

#include "rar/dataset.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar::sim {
namespace {

Item toy_item(int parts, EdgeSet edges) {
  Item item;
  item.category = "Toy";
  item.name = "t";
  item.parts_ct = parts;
  item.connections = std::move(edges);
  return item;
}

TEST(AssemblyOrder, BreadthFirstFromTheBestConnectedPart) {
  // Star around 2 plus a tail 3-4: 2 has the most connections.
  const EdgeSet e{{0, 2}, {1, 2}, {2, 3}, {3, 4}};
  EXPECT_EQ(assembly_order(5, e), (std::vector<int>{2, 0, 1, 3, 4}));
}

TEST(AssemblyOrder, DisconnectedPartsComeAfterTheirComponent) {
  // Components {0,1} and {2,3,4} (3 is the hub); part 5 has no connection.
  const EdgeSet e{{0, 1}, {2, 3}, {3, 4}};
  EXPECT_EQ(assembly_order(6, e), (std::vector<int>{3, 2, 4, 0, 1, 5}));
  EXPECT_EQ(assembly_order(3, {}), (std::vector<int>{0, 1, 2}));
}

TEST(AssemblyOrder, EveryStepOfAConnectedGraphTouchesThePlacedSet) {
  const EdgeSet e{{0, 5}, {1, 3}, {1, 4}, {1, 5}, {2, 5}, {3, 5}, {4, 5}};
  const auto order = assembly_order(6, e);
  ASSERT_EQ(order.size(), 6u);
  for (std::size_t k = 1; k < order.size(); ++k) {
    bool touches = false;
    for (std::size_t j = 0; j < k; ++j)
      touches |= std::binary_search(e.begin(), e.end(), make_edge(order[k], order[j]));
    EXPECT_TRUE(touches) << "step " << k;
  }
}

TEST(PlanFile, ReadsPlainAndJsonPlans) {
  rar::test::TempDir tmp;
  const Item item = toy_item(4, {{0, 1}, {1, 2}, {2, 3}});
  write_file_atomic(tmp.path() / "a.txt", "1, 0\n2 3\n");
  Plan p = read_plan_file(tmp.path() / "a.txt", item);
  EXPECT_EQ(p.order, (std::vector<int>{1, 0, 2, 3}));
  EXPECT_EQ(p.connections, item.connections);  // none given: the ground truth attaches
  write_file_atomic(tmp.path() / "b.json", R"({"order": [3, 2], "connections": [[3, 2]]})");
  p = read_plan_file(tmp.path() / "b.json", item);
  EXPECT_EQ(p.order, (std::vector<int>{3, 2}));
  EXPECT_EQ(p.connections, (EdgeSet{{2, 3}}));
}

TEST(PlanFile, BadPlansNameFileItemAndProblem) {
  rar::test::TempDir tmp;
  const Item item = toy_item(4, {{0, 1}});
  auto expect_error = [&](const std::string& name, const std::string& text,
                          const std::string& needle) {
    write_file_atomic(tmp.path() / name, text);
    try {
      read_plan_file(tmp.path() / name, item);
      ADD_FAILURE() << name << ": no error";
    } catch (const DataError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(name), std::string::npos) << what;
      EXPECT_NE(what.find("Toy/t"), std::string::npos) << what;
      EXPECT_NE(what.find(needle), std::string::npos) << what;
    }
  };
  expect_error("range.txt", "0 1 7", "part 7 is outside 0..3");
  expect_error("twice.txt", "0 1 0", "part 0 appears twice");
  expect_error("word.txt", "0 x 1", "\"x\" is not a part id");
  expect_error("empty.txt", "  \n", "empty");
  expect_error("field.json", R"({"order": "0 1"})", "field \"order\"");
  expect_error("pairs.json", R"({"order": [0], "connections": [[0]]})", "[i, j]");
}

TEST(PlanFile, ResultsLineGivesPlanFromPredictedConnections) {
  rar::test::TempDir tmp;
  const Item item = toy_item(4, {{0, 1}, {1, 2}, {2, 3}});
  write_file_atomic(tmp.path() / "r.jsonl",
                    "{\"item\": \"Other/x\", \"connections\": [[0, 1]]}\n"
                    "{\"item\": \"Toy/t\", \"connections\": [[3, 2], [2, 0], [0, 1]]}\n");
  const Plan p = plan_from_results(tmp.path() / "r.jsonl", item);
  EXPECT_EQ(p.order, (std::vector<int>{0, 1, 2, 3}));  // 0 and 2 tie at two; lowest id
  EXPECT_EQ(p.connections, (EdgeSet{{0, 1}, {0, 2}, {2, 3}}));
  // Pairs outside the item's parts are dropped by the one scoring rule, as score and report
  // drop them: the robot replays what they score.
  EXPECT_EQ(plan_from_results(tmp.path() / "r.jsonl", toy_item(2, {})).connections,
            (EdgeSet{{0, 1}}));
  Item absent = toy_item(2, {});
  absent.name = "absent";
  EXPECT_THROW(plan_from_results(tmp.path() / "r.jsonl", absent), DataError);
}

class RealItems : public ::testing::Test {
 protected:
  static const Dataset& data() {
    static const Dataset ds = Dataset::load(rar::test::real_data_dir());
    return ds;
  }
};

// The paper's three items that exist plus the two stand-ins: the ground-truth order
// assembles each completely, every later step fixed to at least one placed part.
TEST_F(RealItems, GroundTruthOrderSucceedsOnThePaperItems) {
  RAR_REQUIRE_REAL_DATA(dir);
  for (const char* id :
       {"Bench/applaro", "Chair/applaro_3", "Table/lack", "Desk/flisat", "Shelf/laiva"}) {
    const Item* item = data().find(id);
    ASSERT_NE(item, nullptr) << id;
    const Episode ep = run_plan(*item, ground_truth_plan(*item), EpisodeConfig{});
    EXPECT_EQ(ep.outcome, "success") << id << ": " << ep.stop_reason;
    EXPECT_EQ(ep.valid_placed, item->parts_ct) << id;
    ASSERT_EQ(static_cast<int>(ep.steps.size()), item->parts_ct) << id;
    for (std::size_t k = 1; k < ep.steps.size(); ++k)
      EXPECT_FALSE(ep.steps[k].fixed_to.empty()) << id << " step " << k;
    EXPECT_EQ(ep.actions.size(), 4u * item->parts_ct) << id;
    EXPECT_GT(ep.path_length, 2.0 * item->parts_ct) << id;
  }
}

// Table/lack connects 0-2, 0-3, 0-4, 1-3, 1-4, 1-5: part 5 touches only part 1.
TEST_F(RealItems, InvalidPlanIsCaughtAtTheRightStep) {
  RAR_REQUIRE_REAL_DATA(dir);
  const Item* item = data().find("Table/lack");
  ASSERT_NE(item, nullptr);
  Plan plan{{0, 2, 5, 1, 3, 4}, item->connections, "test"};
  const Episode ep = run_plan(*item, plan, EpisodeConfig{});
  EXPECT_EQ(ep.first_invalid_step, 2);
  EXPECT_EQ(ep.valid_placed, 2);
  EXPECT_EQ(ep.outcome, "partial");
  ASSERT_EQ(ep.steps.size(), 3u);  // stops at the invalid step
  EXPECT_FALSE(ep.steps[2].valid);
  EXPECT_TRUE(ep.steps[2].fixed_to.empty());
  EXPECT_NE(ep.stop_reason.find("part 5"), std::string::npos) << ep.stop_reason;

  // Invalid at step 1: nothing connected, so the episode failed.
  const Episode bad =
      run_plan(*item, Plan{{2, 1, 0, 3, 4, 5}, item->connections, "t"}, EpisodeConfig{});
  EXPECT_EQ(bad.first_invalid_step, 1);
  EXPECT_EQ(bad.valid_placed, 1);
  EXPECT_EQ(bad.outcome, "failed");
}

TEST_F(RealItems, SamePlanGivesIdenticalLogsAndSeedChangesThem) {
  RAR_REQUIRE_REAL_DATA(dir);
  const Item* item = data().find("Bench/applaro");
  ASSERT_NE(item, nullptr);
  const Plan plan = ground_truth_plan(*item);
  const std::string a = episode_log_json(run_plan(*item, plan, EpisodeConfig{}));
  const std::string b = episode_log_json(run_plan(*item, plan, EpisodeConfig{}));
  EXPECT_EQ(a, b);
  EpisodeConfig other;
  other.world.seed = 2;
  EXPECT_NE(a, episode_log_json(run_plan(*item, plan, other)));
  EXPECT_NE(a.find("\"outcome\": \"success\""), std::string::npos);
}

// Two processes, same flags: byte-identical episode logs; a bad plan exits 3 naming it.
TEST(SimCli, DeterministicAcrossProcessesAndDataErrors) {
  RAR_REQUIRE_REAL_DATA(dir);
  rar::test::TempDir tmp;
  const std::string base = "--data '" + dir.string() + "' sim --item Bench/applaro --out '";
  for (const char* run : {"a", "b"}) {
    const auto r = rar::test::rar_eval(base + (tmp.path() / run).string() + "'");
    ASSERT_EQ(r.exit_code, 0) << r.out;
    EXPECT_NE(r.out.find("| Bench/applaro | 4 | 4 | Yes |"), std::string::npos) << r.out;
  }
  EXPECT_EQ(read_file(tmp.path() / "a" / "Bench_applaro.episode.json"),
            read_file(tmp.path() / "b" / "Bench_applaro.episode.json"));

  write_file_atomic(tmp.path() / "bad.txt", "0 9");
  const auto r = rar::test::rar_eval(base + (tmp.path() / "c").string() + "' --plan '" +
                                     (tmp.path() / "bad.txt").string() + "'");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("bad.txt"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("part 9"), std::string::npos) << r.out;

  const auto usage = rar::test::rar_eval("--data '" + dir.string() + "' sim");
  EXPECT_EQ(usage.exit_code, 2) << usage.out;
  const auto no_endpoint =
      rar::test::rar_eval("--data '" + dir.string() + "' sim --item Bench/applaro --closed-loop");
  EXPECT_EQ(no_endpoint.exit_code, 2) << no_endpoint.out;
  EXPECT_NE(no_endpoint.out.find("--base-url"), std::string::npos) << no_endpoint.out;
}

}  // namespace
}  // namespace rar::sim
