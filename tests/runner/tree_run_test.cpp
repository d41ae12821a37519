// `run --task tree` end to end against the fake server over HTTP (its scripted replies are
// trees of every kind a model sends: strict, fenced, in prose, cut at the token limit,
// invalid, none), with and without the JSON schema: every request carries the tree task's
// recursive schema (or none) and is valid against OpenAI's OpenAPI document; every line
// records the tree the task's parser reads from its raw text and what validation found;
// the tree metrics of summary.json are src/tree's for the recorded trees; `score` and
// `report` read the same lines into the same figures. On the fixture dataset, whose
// assembly trees are flat.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "openapi_check.hpp"
#include "rar/methods.hpp"
#include "rar/results.hpp"
#include "rar/sim.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using test::FakeReply;
using test::FakeVlmServer;

const char* kItems = "Chair/tiny,Chair/small,Table/mini,Table/low";  // 3, 4, 4, 5 parts

std::vector<json> item_lines(const fs::path& results) {
  std::vector<json> out;
  std::ifstream in(results);
  std::string line;
  while (std::getline(in, line)) {
    json j = json::parse(line);
    if (j["type"] == "item") out.push_back(j);
  }
  return out;
}

// What a model sends, item-independent (the metrics are recomputed from each line's text).
std::vector<FakeReply> tree_replies() {
  std::vector<FakeReply> r;
  for (const char* text : {
           R"({"tree": [0, 1, 2]})",                              // flat over 3 parts
           R"({"tree": [[1, 0], [2, 3]]})",                       // nested, 4 parts
           "Steps:\n```json\n{\"tree\": [[0, 1], 2, 3]}\n```",    // fenced
           R"(I would say {"tree": [[0, 2], [1, 3], 4]} here.)",  // balanced, in prose
           R"({"tree": [[0, 0], 1]})",                            // a part repeated, others missing
           R"({"tree": [[0, 1], [2, 7]]})",                       // out of range
           "I cannot tell the order of assembly.",                // nothing to read
       })
    r.push_back({FakeReply::kAnswer, text});
  FakeReply cut;
  cut.kind = FakeReply::kLength;  // cut at the token limit
  cut.text = R"({"tree": [[0, 1], [2, 3)";
  r.push_back(cut);
  return r;
}

class TreeRunTest : public ::testing::Test {
 protected:
  std::string global() const {
    return "--data '" + fixture.root().string() + "' --work '" + work.string() + "' ";
  }
  std::string args(const fs::path& out, const std::string& extra) const {
    return global() + "run --items " + kItems + " --base-url " + server.base_url() +
           " --model fake-vlm --api-key-env RAR_TREE_RUN_TEST_KEY --rag-retriever thumbnail "
           "--rag-query overview --progress plain --backoff-initial 0.01 --backoff-max 0.05 "
           "--no-cache --out '" +
           out.string() + "' " + extra;
  }

  // Checks every line of `out` against what the task's parser reads from its raw text, and
  // summary.json's tree rows against src/tree's metrics of the recorded trees.
  void check_run(const fs::path& out, const Dataset& ds, std::size_t configs) {
    const std::vector<json> lines = item_lines(out / "results.jsonl");
    ASSERT_EQ(lines.size(), configs * 4);
    std::map<std::string, std::map<std::string, json>> expected;  // config -> item -> metrics
    std::set<std::string> statuses;
    for (const json& l : lines) {
      SCOPED_TRACE(l.dump());
      EXPECT_EQ(l["task"], "tree");
      EXPECT_EQ(l["config"].get<std::string>().rfind("tree/", 0), 0u);
      EXPECT_FALSE(l.contains("edges"));
      const Item& item = *ds.find(l["item"]);
      ASSERT_TRUE(l.contains("raw_text"));
      const TreeAnswer a =
          parse_tree_answer(l["raw_text"].get<std::string>(), item.id(), item.parts_ct);
      const std::string status = l["status"];
      statuses.insert(status);
      std::optional<TreeNode> scored;
      if (!a.ok()) {
        EXPECT_TRUE(status == "parse_error" || status == "truncated");
        EXPECT_EQ(l["parse_strategy"], "none");
        EXPECT_TRUE(l["tree"].is_null());
      } else {
        EXPECT_EQ(l["parse_strategy"], to_string(a.strategy));
        EXPECT_EQ(l["tree"], tree_to_json(a.tree));
        EXPECT_EQ(l["tree_check"]["valid"], a.check.valid());
        EXPECT_EQ(l["tree_check"]["missing"], json(a.check.missing));
        EXPECT_EQ(l["tree_check"]["repeated"], json(a.check.repeated));
        EXPECT_EQ(l["tree_check"]["out_of_range"], json(a.check.out_of_range));
        if (!a.check.valid())
          EXPECT_NE(l["reason"].get<std::string>().find("invalid tree: " + a.check.describe()),
                    std::string::npos);
        if (a.strategy == ParseStrategy::kPartial) EXPECT_EQ(status, "truncated");
        scored = a.tree;
      }
      const TreeScore s =
          score_tree(item, scored ? &*scored : nullptr, item_classes(item, nullptr));
      expected[l["config"]][item.id()] = tree_metrics_json(s);
    }
    // The replies cover valid, invalid, unreadable and cut answers.
    EXPECT_TRUE(statuses.count("ok")) << out;

    const json summary = json::parse(read_file(out / "summary.json"));
    ASSERT_TRUE(summary.contains("trees")) << summary.dump();
    std::set<std::string> rows;
    for (const json& row : summary["trees"]["rows"]) {
      rows.insert(row["label"]);
      if (row["kind"] != "run") continue;
      const auto& want = expected.at(row["label"]);
      ASSERT_EQ(row["items"].size(), 4u);
      double exact = 0;
      for (const json& it : row["items"]) {
        EXPECT_EQ(it["metrics"], want.at(it["item"])) << row["label"] << " " << it["item"];
        exact += it["metrics"]["exact"].get<bool>();
      }
      EXPECT_DOUBLE_EQ(row["overall"]["exact"]["value"].get<double>(), exact / 4);
    }
    for (const auto& [config, items] : expected) EXPECT_TRUE(rows.count(config)) << config;
    EXPECT_TRUE(rows.count("flat") && rows.count("chain"));
    // The flat floor is the fixture's truth.
    for (const json& row : summary["trees"]["rows"])
      if (row["label"] == "flat") EXPECT_EQ(row["overall"]["exact"]["value"], 1.0);

    const std::string tables = read_file(out / "tables.md");
    EXPECT_NE(tables.find("Assembly trees"), std::string::npos);
    for (const auto& [config, items] : expected)
      EXPECT_NE(tables.find("| " + config + " | run |"), std::string::npos) << config;
    // No connection metrics are computed for a tree config: it is not in the main table.
    const std::string main = tables.substr(0, tables.find("Assembly trees"));
    EXPECT_EQ(main.find("| tree/"), std::string::npos) << main;
  }

  test::FixtureDataset fixture;
  test::TempDir tmp;
  fs::path work = tmp.path() / "work";
  FakeVlmServer server;
};

TEST_F(TreeRunTest, TreeTaskEndToEndWithAndWithoutTheSchema) {
  ::setenv("RAR_TREE_RUN_TEST_KEY", "sk-tree", 1);
  const Dataset ds = Dataset::load(fixture.root());
  const PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  const json tree_format = prompts.response_format("tree");

  // zero-shot and oracle over 4 items: 8 requests, 8 scripted replies (in any order).
  server.script(tree_replies());
  const fs::path out = tmp.path() / "schema";
  auto r = test::rar_eval(args(out, "--method zero-shot,oracle --task tree"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::vector<json> bodies;
  for (const auto& s : server.requests()) {
    EXPECT_TRUE(s.valid) << s.problem;
    ASSERT_TRUE(s.body.contains("response_format")) << s.body.dump();
    EXPECT_EQ(s.body["response_format"], tree_format);
    bodies.push_back(s.body);
  }
  ASSERT_EQ(bodies.size(), 8u);
  check_run(out, ds, 2);

  // score and report read the same lines into the same figures.
  auto sc = test::rar_eval(global() + "score --items " + kItems +
                           " --floors none --format json -p '" + out.string() + "'");
  ASSERT_EQ(sc.exit_code, 0) << sc.out;
  const json summary = json::parse(read_file(out / "summary.json"));
  const json scores = json::parse(sc.out.substr(sc.out.find('{')));
  ASSERT_TRUE(scores.contains("trees")) << sc.out;
  ASSERT_EQ(scores["trees"]["rows"].size(), summary["trees"]["rows"].size());
  for (std::size_t i = 0; i < summary["trees"]["rows"].size(); ++i)
    EXPECT_EQ(scores["trees"]["rows"][i]["items"], summary["trees"]["rows"][i]["items"]);
  const fs::path rep = tmp.path() / "report";
  auto rp = test::rar_eval(global() + "report --floors none --results '" + out.string() +
                           "' --out '" + rep.string() + "'");
  ASSERT_EQ(rp.exit_code, 0) << rp.out;
  const json report = json::parse(read_file(rep / "report.json"));
  ASSERT_TRUE(report.contains("trees")) << rp.out;
  for (std::size_t i = 0; i < summary["trees"]["rows"].size(); ++i)
    EXPECT_EQ(report["trees"]["rows"][i]["overall"], summary["trees"]["rows"][i]["overall"]);
  EXPECT_NE(read_file(rep / "report.md").find("| tree/oracle | run |"), std::string::npos);

  // Without the schema: no response_format, the same parsing and metrics. connections and
  // tree in one run: connections ids unchanged beside the tree ones.
  server.script(tree_replies());
  const fs::path plain = tmp.path() / "plain";
  auto p = test::rar_eval(args(plain, "--method zero-shot --task tree --no-json-schema"));
  ASSERT_EQ(p.exit_code, 0) << p.out;
  const std::vector<test::SeenRequest> seen = server.requests();
  ASSERT_EQ(seen.size(), 12u);
  for (std::size_t i = 8; i < seen.size(); ++i) {
    const auto& s = seen[i];
    EXPECT_TRUE(s.valid) << s.problem;
    EXPECT_FALSE(s.body.contains("response_format")) << s.body.dump();
    bodies.push_back(s.body);
  }
  check_run(plain, ds, 1);

  RAR_REQUIRE_OPENAPI(doc);
  const auto v =
      test::validate_openapi("CreateChatCompletionRequest", bodies, tmp.path() / "bodies", "tree");
  EXPECT_EQ(v.exit_code, 0) << v.out;
}

TEST_F(TreeRunTest, BothTasksInOneRunAndAnUnknownTaskListsTheTasks) {
  ::setenv("RAR_TREE_RUN_TEST_KEY", "sk-tree", 1);
  const fs::path out = tmp.path() / "both";
  // The default answerer echoes the oracle's connections and answers connections otherwise:
  // a tree request gets no tree from it (parse_error), a connections one its document.
  auto r = test::rar_eval(args(out, "--method oracle --task connections,tree"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::map<std::string, std::set<std::string>> status_by_config;
  for (const json& l : item_lines(out / "results.jsonl"))
    status_by_config[l["config"]].insert(l["status"]);
  EXPECT_EQ(status_by_config["oracle"], std::set<std::string>{"ok"});
  EXPECT_EQ(status_by_config["tree/oracle"], std::set<std::string>{"parse_error"});
  const json run = json::parse(
      read_file(out / "results.jsonl").substr(0, read_file(out / "results.jsonl").find('\n')));
  EXPECT_EQ(run["config"]["task"], json::parse(R"(["connections", "tree"])"));
  EXPECT_EQ(run["configs"], json::parse(R"(["oracle", "tree/oracle"])"));
  const json summary = json::parse(read_file(out / "summary.json"));
  ASSERT_TRUE(summary.contains("trees"));
  for (const json& row : summary["trees"]["rows"])
    if (row["label"] == "tree/oracle") EXPECT_EQ(row["overall"]["valid"]["value"], 0.0);

  const fs::path bad = tmp.path() / "bad";
  auto u = test::rar_eval(args(bad, "--method zero-shot --task order"));
  EXPECT_EQ(u.exit_code, 2) << u.out;
  EXPECT_NE(u.out.find("order"), std::string::npos) << u.out;
  EXPECT_NE(u.out.find("connections"), std::string::npos) << u.out;
  EXPECT_NE(u.out.find("tree"), std::string::npos) << u.out;
  EXPECT_FALSE(fs::exists(bad / "results.jsonl"));
}

// The tree downstream (issue 24, item 6): a tree plan's joins and their validity; sim
// --results of a tree run replays it; the viewer draws both trees; the gate covers the
// tree cells.
TEST(TreePlan, JoinsChildrenBeforeParentsAndJudgesEachJoin) {
  Item item;
  item.category = "Chair";
  item.name = "t";
  item.parts_ct = 5;
  // [[0, 1], [2, [3, 4]]]: joins {0,1}, {3,4}, {2,3,4}, then the root.
  const sim::Plan p =
      sim::plan_from_tree(item, tree_from_json(json::parse("[[0, 1], [2, [3, 4]]]"), "t"), "test");
  ASSERT_EQ(p.tree_steps.size(), 4u);
  EXPECT_EQ(p.tree_steps[0].joins, (std::vector<long>{0, 1}));
  EXPECT_EQ(p.tree_steps[1].joins, (std::vector<long>{3, 4}));
  EXPECT_EQ(p.tree_steps[2].joins, (std::vector<long>{2, 3, 4}));
  EXPECT_EQ(p.tree_steps[3].joins, (std::vector<long>{0, 1, 2, 3, 4}));
  EXPECT_EQ(p.order, (std::vector<int>{0, 1, 3, 4, 2}));
  for (const auto& s : p.tree_steps) EXPECT_TRUE(s.valid) << s.why;
  // Every member attached to its join's first member: {0,1}, {3,4}, {2,3}, {0,3}.
  EXPECT_EQ(p.connections, (EdgeSet{{0, 1}, {0, 3}, {2, 3}, {3, 4}}));
  const auto rule = sim::tree_validity(p);
  EXPECT_EQ(rule(2, {0, 1, 3, 4}), "");

  // A repeated and an out-of-range part: those joins and every join above them are
  // invalid; a missing part is never placed.
  const sim::Plan bad =
      sim::plan_from_tree(item, tree_from_json(json::parse("[[0, 1], [1, 9], 3]"), "t"), "test");
  ASSERT_EQ(bad.tree_steps.size(), 3u);
  EXPECT_TRUE(bad.tree_steps[0].valid);
  EXPECT_FALSE(bad.tree_steps[1].valid);
  EXPECT_NE(bad.tree_steps[1].why.find("part 1 is already placed"), std::string::npos);
  EXPECT_NE(bad.tree_steps[1].why.find("part 9 is not a part of the item"), std::string::npos);
  EXPECT_FALSE(bad.tree_steps[2].valid);
  EXPECT_EQ(bad.order, (std::vector<int>{0, 1, 3}));
  EXPECT_NE(sim::tree_validity(bad)(3, {0, 1}).find("join 3 of the tree"), std::string::npos);
}

TEST_F(TreeRunTest, SimViewerAndGateReadTheTreeRun) {
  ::setenv("RAR_TREE_RUN_TEST_KEY", "sk-tree", 1);
  // Chair/tiny has 3 parts (its truth is flat): a nested valid tree and an invalid one.
  server.script({{FakeReply::kAnswer, R"({"tree": [[0, 1], 2]})"},
                 {FakeReply::kAnswer, R"({"tree": [[0, 0], 2]})"}});
  const fs::path out = tmp.path() / "down";
  auto r = test::rar_eval(global() + "run --items Chair/tiny --base-url " + server.base_url() +
                          " --model fake-vlm --api-key-env RAR_TREE_RUN_TEST_KEY --progress plain "
                          "--no-cache --method zero-shot,oracle --task tree --out '" +
                          out.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::map<std::string, json> by_config;
  for (const json& l : item_lines(out / "results.jsonl")) by_config[l["config"]] = l;
  ASSERT_EQ(by_config.size(), 2u);

  for (const auto& [config, line] : by_config) {
    SCOPED_TRACE(config);
    const bool valid = line["tree_check"]["valid"].get<bool>();
    const fs::path sim_out = tmp.path() / ("sim-" + std::to_string(valid));
    auto s = test::rar_eval(global() + "sim --item Chair/tiny --results '" + out.string() +
                            "' --run-config " + config + " --out '" + sim_out.string() + "'");
    ASSERT_EQ(s.exit_code, 0) << s.out;
    const json ep = json::parse(read_file(sim_out / "Chair_tiny.episode.json"));
    ASSERT_TRUE(ep.contains("tree_steps")) << ep.dump().substr(0, 400);
    EXPECT_EQ(ep["plan_source"], "results:down:" + config);
    if (valid) {
      EXPECT_EQ(ep["tree_steps"].size(), 2u);  // {0,1}, then the root
      EXPECT_EQ(ep["tree_steps"][0]["joins"], json::parse("[0, 1]"));
      EXPECT_EQ(ep["outcome"], "success") << ep["stop_reason"];
    } else {
      EXPECT_EQ(ep["tree_steps"][0]["valid"], false);
      EXPECT_NE(ep["outcome"], "success");
      EXPECT_NE(ep["stop_reason"].get<std::string>().find("join 1 of the tree"), std::string::npos)
          << ep["stop_reason"];
    }
  }

  // The viewer: both trees as one SVG, the matched sub-assemblies marked.
  const fs::path site = tmp.path() / "site";
  auto v = test::rar_eval(global() + "view '" + out.string() + "' --floors none --out '" +
                          site.string() + "'");
  ASSERT_EQ(v.exit_code, 0) << v.out;
  int pages = 0;
  for (const auto& e : fs::recursive_directory_iterator(site)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("tree_", 0) != 0 || e.path().parent_path().filename() != "items") continue;
    ++pages;
    const std::string html = read_file(e.path());
    EXPECT_NE(html.find("<svg id=\"tree\""), std::string::npos) << name;
    EXPECT_NE(html.find("<th>Sub-asm. F1</th>"), std::string::npos) << name;
    EXPECT_EQ(html.find("id=\"graph\""), std::string::npos) << name;
    // Flat truth: the predicted {0,1} is not a true sub-assembly (unmatched), the roots grey.
    EXPECT_NE(html.find("class=\"tree-node unmatched\""), std::string::npos) << name;
    EXPECT_NE(html.find("class=\"tree-node root\""), std::string::npos) << name;
  }
  EXPECT_EQ(pages, 2);

  // The gate: --write-baseline holds the tree cells, and a report of the same run passes it.
  const fs::path base = tmp.path() / "baseline.json";
  auto w =
      test::rar_eval(global() + "report --floors none --results '" + out.string() + "' --out '" +
                     (tmp.path() / "rep1").string() + "' --write-baseline '" + base.string() + "'");
  ASSERT_EQ(w.exit_code, 0) << w.out;
  const json b = json::parse(read_file(base));
  std::set<std::string> rows;
  for (const json& c : b["cells"])
    if (c["table"] == "tree_results")
      rows.insert(c["row"].get<std::string>() + "/" + c["column"].get<std::string>());
  EXPECT_TRUE(rows.count("tree/zero-shot/exact") && rows.count("flat/subassembly_f1") &&
              rows.count("chain/triplets"))
      << b.dump();
  auto g =
      test::rar_eval(global() + "report --floors none --results '" + out.string() + "' --out '" +
                     (tmp.path() / "rep2").string() + "' --baseline '" + base.string() + "'");
  EXPECT_EQ(g.exit_code, 0) << g.out;
  // A tree cell above what the run scores fails the gate, naming it.
  json raised = b;
  for (json& c : raised["cells"])
    if (c["table"] == "tree_results" && c["row"] == "tree/oracle" && c["column"] == "valid")
      c["value"] = 2.0;
  std::ofstream(tmp.path() / "raised.json") << raised.dump();
  auto f = test::rar_eval(global() + "report --floors none --results '" + out.string() +
                          "' --out '" + (tmp.path() / "rep3").string() + "' --baseline '" +
                          (tmp.path() / "raised.json").string() + "'");
  EXPECT_NE(f.exit_code, 0) << f.out;
  EXPECT_NE(f.out.find("table 'tree_results', method 'tree/oracle', valid"), std::string::npos)
      << f.out;
}

}  // namespace
}  // namespace rar
