// The tree task (issue 24) as the task registry holds it: its config ids, its prompt files
// and response schema (the subset OpenAI's strict structured outputs accept, checked by
// walking it and by validating trees against it with python3-jsonschema, and the
// response_format as OpenAI's OpenAPI document defines it), the requests it builds (its
// own system and answer templates around every method's material; its oracle the item's
// own manual plus its ground-truth connections), its parser and the record of what
// validation found, and its configs' fingerprints (connections' unchanged).
#include <gtest/gtest.h>

#include <fstream>
#include <set>

#include "openapi_check.hpp"
#include "rar/methods.hpp"
#include "rar/runner.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// Every page is a distinct file name: what the builder sends, without the dataset.
class NamedMaterials : public MaterialSource {
 public:
  explicit NamedMaterials(std::vector<Item> items) : items_(std::move(items)) {}
  fs::path overview_image(const Item& item) override { return item.name + "-overview.png"; }
  std::vector<fs::path> manual_pages(const Item& item) override {
    return {item.name + "-p0.png", item.name + "-p1.png", item.name + "-p2.png"};
  }
  RetrievalHit find_manual(const Item& target) override { return {&target, 1, -1, "bm25"}; }
  std::vector<RetrievalHit> similar_items(const Item& target, int k, RetrievalScope) override {
    std::vector<RetrievalHit> out;
    for (const Item& i : items_)
      if (i.id() != target.id() && static_cast<int>(out.size()) < k)
        out.push_back({&i, 0.9, 0.2, "clip"});
    return out;
  }

 private:
  std::vector<Item> items_;
};

std::vector<Item> three_items() {
  std::vector<Item> items(3);
  for (int i = 0; i < 3; ++i) {
    items[i].category = "Chair";
    items[i].name = "c" + std::to_string(i);
    items[i].parts_ct = 4;
    items[i].connections = {{0, 1}, {1, 2}, {2, 3}};
  }
  return items;
}

std::string text_of(const Message& m) {
  std::string s;
  for (const ContentPart& p : m.content) s += p.text + "\n";
  return s;
}

TEST(TreeTask, RegistryAndConfigIds) {
  ASSERT_GE(task_registry().size(), 2u);
  EXPECT_EQ(task_registry().front().name, "connections");  // the default
  EXPECT_EQ(task_names(), (std::vector<std::string>{"connections", "tree"}));
  ASSERT_NE(find_task("tree"), nullptr);
  EXPECT_EQ(find_task("trees"), nullptr);
  // Connections ids are unchanged; tree ids carry the task.
  EXPECT_EQ((MethodConfig{"full-manual"}).id(), "full-manual");
  EXPECT_EQ((MethodConfig{"full-manual", 3, RetrievalScope::kWithin, "tree"}).id(),
            "tree/full-manual");
  EXPECT_EQ((MethodConfig{"rag-images", 3, RetrievalScope::kCross, "tree"}).id(),
            "tree/rag-images/k=3/cross");
  EXPECT_EQ(task_of_config_id("tree/oracle").name, "tree");
  EXPECT_EQ(task_of_config_id("oracle").name, "connections");

  // Task by task, in the order given; a predictor once, answering connections.
  std::vector<std::string> ids;
  for (const RunConfig& c : expand_run_configs({"zero-shot", "similar-overviews", "chain"}, {2},
                                               {RetrievalScope::kWithin}, {"connections", "tree"}))
    ids.push_back(c.id());
  EXPECT_EQ(ids, (std::vector<std::string>{"zero-shot", "similar-overviews/k=2/within", "chain",
                                           "tree/zero-shot", "tree/similar-overviews/k=2/within"}));
  try {
    expand_run_configs({"zero-shot"}, {3}, {RetrievalScope::kWithin}, {"order"});
    ADD_FAILURE() << "an unknown task was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("unknown task 'order'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("connections, tree"), std::string::npos) << e.what();
  }
}

// The strict-mode rules OpenAI states for a schema: every object lists all its properties
// as required and forbids others; a $ref points into the root's $defs; the root is an
// object. Returns the first violation at `path`, or "".
std::string strict_violation(const json& s, const json& root, const std::string& path) {
  if (!s.is_object()) return path + ": not a schema object";
  if (s.contains("$ref")) {
    const std::string ref = s["$ref"];
    const std::string prefix = "#/$defs/";
    if (ref.rfind(prefix, 0) != 0 || !root["$defs"].contains(ref.substr(prefix.size())))
      return path + ": $ref " + ref + " does not resolve into $defs";
    return "";
  }
  if (s.contains("anyOf")) {
    for (std::size_t i = 0; i < s["anyOf"].size(); ++i)
      if (auto v =
              strict_violation(s["anyOf"][i], root, path + ".anyOf[" + std::to_string(i) + "]");
          !v.empty())
        return v;
    return "";
  }
  const std::string type = s.value("type", "");
  if (type == "object") {
    if (s.value("additionalProperties", json(true)) != json(false))
      return path + ": additionalProperties is not false";
    std::set<std::string> props, required;
    for (const auto& [k, v] : s["properties"].items()) {
      props.insert(k);
      if (auto r = strict_violation(v, root, path + "." + k); !r.empty()) return r;
    }
    for (const json& r : s["required"]) required.insert(r.get<std::string>());
    if (props != required) return path + ": not every property is required";
  } else if (type == "array") {
    if (!s.contains("items")) return path + ": an array without items";
    return strict_violation(s["items"], root, path + ".items");
  } else if (type != "integer" && type != "string" && type != "number" && type != "boolean") {
    return path + ": type '" + type + "'";
  }
  return "";
}

TEST(TreeTask, ResponseSchemaIsRecursiveAndStrict) {
  const PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  const json& format = prompts.response_format("tree");
  EXPECT_EQ(format, json::parse(read_file(PromptSet::default_dir() / "tree_response_format.json")));
  EXPECT_EQ(prompts.response_format("connections"), prompts.response_format());
  EXPECT_THROW(prompts.response_format("order"), std::invalid_argument);
  ASSERT_EQ(format["type"], "json_schema");
  EXPECT_EQ(format["json_schema"]["strict"], true);
  const json& schema = format["json_schema"]["schema"];
  EXPECT_EQ(schema["type"], "object");
  EXPECT_EQ(strict_violation(schema, schema, "schema"), "");
  for (const auto& [name, def] : schema["$defs"].items())
    EXPECT_EQ(strict_violation(def, schema, "$defs." + name), "");
  // Recursive: the node's items may be the node itself.
  EXPECT_NE(schema["$defs"].dump().find("\"$ref\":\"#/$defs/"), std::string::npos);

  // Real trees validate against it, non-trees do not (python3-jsonschema, Draft 2020-12).
  test::TempDir tmp;
  const fs::path schema_file = tmp.path() / "schema.json";
  std::ofstream(schema_file) << schema.dump();
  auto validates = [&](const std::string& doc) {
    const fs::path f = tmp.path() / "doc.json";
    std::ofstream(f) << doc;
    return test::run_command(
               "python3 -c 'import json,sys,jsonschema; "
               "jsonschema.Draft202012Validator(json.load(open(sys.argv[1])))."
               "validate(json.load(open(sys.argv[2])))' " +
               test::shell_quoted(schema_file) + " " + test::shell_quoted(f))
               .exit_code == 0;
  };
  EXPECT_TRUE(validates(R"({"tree": [[0, 1], [2, [3, 4]], 5]})"));
  EXPECT_TRUE(validates(R"({"tree": [0, 1, 2]})"));
  EXPECT_FALSE(validates(R"({"tree": [[0, "1"], 2]})"));
  EXPECT_FALSE(validates(R"({"tree": [[0, 1]], "note": "x"})"));
  EXPECT_FALSE(validates(R"({"connections": []})"));

  // As OpenAI's published OpenAPI document defines a response_format.
  RAR_REQUIRE_OPENAPI(doc);
  const auto r = test::validate_openapi("ResponseFormatJsonSchema", {format}, tmp.path(), "fmt");
  EXPECT_EQ(r.exit_code, 0) << r.out;
}

TEST(TreeTask, RequestsAskForTheTreeAroundEveryMethodsMaterial) {
  std::vector<Item> items = three_items();
  NamedMaterials materials(items);
  const PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  RequestBuilder builder(prompts, materials);
  for (const MethodSpec& m : method_registry()) {
    const BuiltRequest c = builder.build({m.name, 2, RetrievalScope::kWithin}, items[0]);
    const BuiltRequest t = builder.build({m.name, 2, RetrievalScope::kWithin, "tree"}, items[0]);
    ASSERT_TRUE(t.request.response_format) << m.name;
    EXPECT_EQ(*t.request.response_format, prompts.response_format("tree")) << m.name;
    EXPECT_EQ(*c.request.response_format, prompts.response_format()) << m.name;
    const std::string system = text_of(t.request.messages[0]);
    EXPECT_NE(system.find("sub-assembly"), std::string::npos) << m.name;
    EXPECT_NE(system.find("does not matter"), std::string::npos) << m.name;
    EXPECT_NE(system.find("{\"tree\":"), std::string::npos) << m.name;
    const std::string user = text_of(t.request.messages[1]);
    EXPECT_NE(user.find("assembly tree of the 4 parts"), std::string::npos) << m.name << user;
    EXPECT_EQ(user.find("list every connection"), std::string::npos) << m.name;
    if (m.name == "oracle") continue;
    // The same material as the connections request: the same images, the same retrieval.
    EXPECT_EQ(t.images, c.images) << m.name;
    EXPECT_EQ(t.retrieved, c.retrieved) << m.name;
  }
  // The tree oracle: the item's own manual and its ground-truth connections.
  const BuiltRequest o = builder.build({"oracle", 3, RetrievalScope::kWithin, "tree"}, items[1]);
  EXPECT_EQ(o.images, 1 + 3);
  EXPECT_EQ(o.retrieved, std::vector<std::string>{"Chair/c1"});
  const std::string user = text_of(o.request.messages[1]);
  EXPECT_NE(user.find(R"({"connections":[{"part1":0,"part2":1},{"part1":1,"part2":2},)"
                      R"({"part1":2,"part2":3}]})"),
            std::string::npos)
      << user;
  int pages = 0;
  for (const ContentPart& p : o.request.messages[1].content)
    pages += p.image.string().rfind("c1-p", 0) == 0;
  EXPECT_EQ(pages, 3);
}

TEST(TreeTask, ParserReadsWithTheFallbacksAndRecordsProblemsUnrepaired) {
  const TaskSpec& tree = *find_task("tree");
  Item item;
  item.category = "Chair";
  item.name = "c";
  item.parts_ct = 4;
  TaskAnswer a = tree.parse(R"({"tree": [[0, 1], [2, 3]]})", item);
  EXPECT_EQ(a.strategy, "strict");
  EXPECT_EQ(a.tree, "[[0,1],[2,3]]");
  ASSERT_TRUE(a.tree_check);
  EXPECT_TRUE(a.tree_check->valid());
  EXPECT_EQ(a.count, 4u);
  EXPECT_EQ(a.problems, "");

  a = tree.parse("Here:\n```json\n{\"tree\": [3, [1, 0], 2]}\n```\n", item);
  EXPECT_EQ(a.strategy, "fenced");
  EXPECT_EQ(a.tree, "[3,[1,0],2]");  // as given: child order kept

  a = tree.parse(R"(The tree is {"tree": [[0, 1], 2, 3]} I think.)", item);
  EXPECT_EQ(a.strategy, "balanced");

  // Cut at the token limit: the ids before the cut, their lists closed.
  a = tree.parse(R"({"tree": [[0, 1], [2, 3)", item);
  EXPECT_EQ(a.strategy, "partial");
  EXPECT_TRUE(a.partial);
  EXPECT_EQ(a.tree, "[[0,1],[2]]");
  EXPECT_EQ(a.tree_check->missing, std::vector<int>{3});

  // Missing, repeated and out-of-range parts are reported, the tree kept as given.
  a = tree.parse(R"({"tree": [[0, 0], [2, 9]]})", item);
  EXPECT_EQ(a.strategy, "strict");
  EXPECT_EQ(a.tree, "[[0,0],[2,9]]");
  EXPECT_FALSE(a.tree_check->valid());
  EXPECT_EQ(a.tree_check->missing, (std::vector<int>{1, 3}));
  EXPECT_EQ(a.tree_check->repeated, std::vector<int>{0});
  EXPECT_EQ(a.tree_check->out_of_range, std::vector<long>{9});
  EXPECT_NE(a.problems.find("missing"), std::string::npos) << a.problems;

  a = tree.parse(R"({"connections": [{"part1": 0, "part2": 1}]})", item);
  EXPECT_FALSE(a.ok());
  EXPECT_NE(a.error.find("Chair/c"), std::string::npos) << a.error;

  // The connections task's parser is parse_connections: validated entries.
  a = find_task("connections")
          ->parse(R"({"connections": [{"part1": 1, "part2": 0}, )"
                  R"({"part1": 0, "part2": 7}]})",
                  item);
  EXPECT_EQ(a.strategy, "strict");
  EXPECT_EQ(a.entries, (std::vector<std::pair<long, long>>{{0, 1}}));
  EXPECT_EQ(a.dropped.out_of_range, 1);
  EXPECT_FALSE(a.tree);
}

// A tree line keeps its tree and what validation found through the one record; what it is
// scored on follows the one status rule.
TEST(TreeTask, TheResultsLineHoldsTheTreeAndItsCheck) {
  ResultLine line;
  line.config = "tree/zero-shot";
  line.method = "zero-shot";
  line.item = "Chair/c";
  line.task = "tree";
  line.tree = "[[0,0],[2,9]]";
  line.tree_check = TreeCheckRecord{{1, 3}, {0}, {9}, 0};
  const json j = line.to_json();
  EXPECT_EQ(j["task"], "tree");
  EXPECT_EQ(j["tree"], json::parse("[[0,0],[2,9]]"));
  EXPECT_EQ(j["tree_check"]["valid"], false);
  EXPECT_EQ(j["tree_check"]["repeated"], json::parse("[0]"));
  EXPECT_FALSE(j.contains("edges"));
  const ResultLine back = ResultLine::from_json(j, "t:1");
  EXPECT_TRUE(back.is_tree());
  EXPECT_EQ(back.tree, line.tree);
  ASSERT_TRUE(back.tree_check);
  EXPECT_EQ(back.tree_check->missing, (std::vector<int>{1, 3}));
  EXPECT_EQ(back.tree_check->out_of_range, std::vector<long>{9});
  EXPECT_EQ(back.extra, "");
  ASSERT_TRUE(scored_tree(back));
  EXPECT_EQ(tree_to_string(*scored_tree(back)), "[[0,0],[2,9]]");

  ResultLine failed = back;
  failed.status = Status::kParseError;
  EXPECT_FALSE(scored_tree(failed));  // scored as missing
  // A connections line has no tree and is written as before (no "task").
  ResultLine conn;
  conn.config = "zero-shot";
  conn.item = "Chair/c";
  EXPECT_FALSE(conn.to_json().contains("task"));
  EXPECT_FALSE(scored_tree(conn));
  // A mistyped tree or task is an error naming the field.
  json bad = j;
  bad["tree"] = "[[0,1]]";
  EXPECT_THROW(ResultLine::from_json(bad, "t:2"), DataError);
  bad = j;
  bad["task"] = "order";
  try {
    ResultLine::from_json(bad, "t:3");
    ADD_FAILURE();
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("'task'"), std::string::npos) << e.what();
  }
}

// A tree config's fingerprint holds the tree templates and schema; a connections config's
// is what it was before the task existed (so earlier runs resume).
TEST(TreeTask, FingerprintsHoldTheTasksOwnWording) {
  const PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  EndpointOptions e;
  e.model = "m";
  MaterialOptions mo;
  const auto configs = expand_run_configs({"zero-shot", "oracle"}, {3}, {RetrievalScope::kWithin},
                                          {"connections", "tree"});
  const auto fp = config_fingerprints(e, mo, configs, prompts);
  ASSERT_EQ(fp.size(), 4u);
  EXPECT_EQ(fp.at("zero-shot")["prompts"],
            prompts.digest_of(PromptSet::templates_of(*find_method("zero-shot"))));
  EXPECT_EQ(
      fp.at("tree/zero-shot")["prompts"],
      prompts.digest_of({"tree_system", "baseline", "tree_answer"}, "tree_response_format.json"));
  EXPECT_EQ(fp.at("tree/oracle")["prompts"],
            prompts.digest_of({"tree_system", "baseline", "tree_answer", "tree_oracle"},
                              "tree_response_format.json"));
  EXPECT_NE(fp.at("tree/zero-shot")["prompts"], fp.at("zero-shot")["prompts"]);
}

}  // namespace
}  // namespace rar
