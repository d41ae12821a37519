// The closed loop against the fake OpenAI-compatible server (the project's one test
// double): replies naming placed, unknown or unreadable parts are counted as errors, not
// crashes, and the robot still assembles what the valid replies name.
#include <gtest/gtest.h>

#include <stdexcept>

#include "fake_vlm_server.hpp"
#include "rar/parse.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"
#include "support.hpp"

namespace rar::sim {
namespace {

TEST(ParseNextPart, ReadsTheFormsModelsWrite) {
  EXPECT_EQ(parse_next_part(R"({"next_part": 3})").part, 3);
  EXPECT_EQ(parse_next_part("Sure.\n```json\n{\"next_part\": \"part_12\"}\n```").part, 12);
  EXPECT_EQ(parse_next_part(R"({"next_part": "7"})").part, 7);
  EXPECT_TRUE(parse_next_part(R"({"done": true})").done);
  EXPECT_FALSE(parse_next_part("part 3 please").error.empty());
  EXPECT_FALSE(parse_next_part(R"({"next_part": "leg"})").error.empty());
  EXPECT_FALSE(parse_next_part(R"({"part": 2})").error.empty());
}

// A reply cut at the token limit (what a schema-bound small model leaves after padding
// with whitespace): the value it completed is read; one it did not complete is not.
TEST(ParseNextPart, SalvagesWhatACutReplyCompleted) {
  const Choice done = parse_next_part("{\"done\"\n\n  \t\t\t:\n  true,");
  EXPECT_TRUE(done.done) << done.error;
  const Choice part = parse_next_part("{\"next_part\" : 12,\n \"do");
  EXPECT_TRUE(part.error.empty()) << part.error;
  EXPECT_EQ(part.part, 12);
  EXPECT_FALSE(parse_next_part("{\"next_part\": 1").error.empty()) << "1 may be 12, cut";
  EXPECT_FALSE(parse_next_part("{\"done\": tr").error.empty());
  EXPECT_FALSE(parse_next_part("{\"next_part\": \"leg\",").error.empty());
}

// rar::first_json_object (parse.hpp), the one balanced-object finder, as parse_next_part
// uses it: string-aware, skipping candidates that are not JSON objects.
TEST(FirstJsonObject, FindsTheFirstObjectThatParses) {
  auto found = [](std::string_view t) { return std::string(first_json_object(t).value_or("-")); };
  EXPECT_EQ(found(R"(a {"k": 1} b {"k": 2})"), R"({"k": 1})");
  EXPECT_EQ(found(R"(see {braces} and {"k": "}"} then)"), R"({"k": "}"})");
  EXPECT_EQ(found(R"({"s": "a \" { b", "n": [1, {"x": 2}]})"),
            R"({"s": "a \" { b", "n": [1, {"x": 2}]})");
  EXPECT_EQ(found(R"(outer {not json {"inner": true}})"), R"({"inner": true})");
  EXPECT_EQ(found("no object [1, 2]"), "-");
  EXPECT_EQ(found(R"({"never": "closes")"), "-");
  EXPECT_EQ(found(""), "-");
}

// Braces inside JSON strings do not end or open the object (rar::first_json_object).
TEST(ParseNextPart, BracesInsideStringsDoNotConfuseIt) {
  EXPECT_EQ(parse_next_part(R"(Next: {"why": "its } peg", "next_part": 4})").part, 4);
  EXPECT_EQ(parse_next_part(R"({"why": "a { hole", "next_part": 5})").part, 5);
  EXPECT_EQ(parse_next_part(R"(Use {braces} then {"next_part": 6} ok)").part, 6);
  EXPECT_TRUE(parse_next_part(R"(x {"done": true, "note": "}}"})").done);
}

// The closed-loop prompt goes through rar::render_template: a placeholder without a value
// fails before any request, naming the file and the placeholder, and values are verbatim.
TEST(ClosedLoop, PromptPlaceholdersAreCheckedAndFilledVerbatim) {
  rar::test::TempDir tmp;
  rar::test::FakeExpectations expect;
  expect.images = 1;  // the screenshot only
  rar::test::FakeVlmServer server(expect);
  server.script({{rar::test::FakeReply::kAnswer, R"({"next_part": 0})"}});
  EndpointOptions e;
  e.base_url = server.base_url();
  e.model = "fake-vlm";
  e.api_key_env = "";
  e.backoff_initial_s = 0.01;
  e.timeout_s = 20;
  VlmClient client(e, {}, tmp.path() / "work");

  Item item;
  item.category = "Toy";
  item.name = R"(a "b" <c> & d)";
  item.parts_ct = 2;
  WorldConfig wc;
  wc.parts = 2;
  World world(wc);
  SceneState scene;
  scene.world = &world;

  ClosedLoopMaterial m;
  m.screenshot_dir = tmp.path() / "shots";
  m.prompt_file = tmp.path() / "bad.txt";
  write_file_atomic(m.prompt_file, "Assemble {{name}} with {{tool}}.\n");
  {
    VlmChooser chooser(client, item, m, 64, 64);
    try {
      chooser.next(scene);
      ADD_FAILURE() << "a placeholder without a value was filled";
    } catch (const std::invalid_argument& err) {
      EXPECT_EQ(std::string(err.what()), m.prompt_file.string() + ": no value for {{tool}}");
    }
  }
  EXPECT_EQ(server.request_count(), 0);

  m.prompt_file = tmp.path() / "good.txt";
  write_file_atomic(m.prompt_file, "Assemble the {{category}} {{name}} (step {{step}}).\n");
  m.response_format_file = default_prompts_dir() / "sim_next_part_format.json";
  VlmChooser chooser(client, item, m, 64, 64);
  EXPECT_EQ(chooser.next(scene).part, 0);
  ASSERT_EQ(server.requests().size(), 1u);
  // The chooser's request carries its answer's schema, as every method's does.
  const nlohmann::json body = server.requests()[0].body;
  const nlohmann::json format = body.value("response_format", nlohmann::json::object());
  EXPECT_EQ(format.value("type", ""), "json_schema") << body.dump();
  EXPECT_EQ(format["json_schema"]["name"], "next_part");
  EXPECT_EQ(format["json_schema"]["schema"]["required"],
            nlohmann::json::parse(R"(["next_part", "done"])"));
  EXPECT_NE(server.requests()[0].user_text.find(R"(Assemble the Toy a "b" <c> & d (step 1).)"),
            std::string::npos)
      << server.requests()[0].user_text;
}

TEST(ClosedLoop, BadRepliesAreCountedAndTheAssemblyStillCompletes) {
  rar::test::TempDir tmp;
  rar::test::FakeExpectations expect;
  expect.images = 2;  // one manual page stand-in + the screenshot
  rar::test::FakeVlmServer server(expect);
  server.script({{rar::test::FakeReply::kAnswer, R"({"next_part": 0})"},
                 {rar::test::FakeReply::kAnswer, R"({"next_part": 0})"},  // already placed
                 {rar::test::FakeReply::kAnswer, "I am not sure."},       // unreadable
                 {rar::test::FakeReply::kAnswer, R"({"next_part": 1})"},
                 {rar::test::FakeReply::kAnswer, R"({"next_part": 42})"},  // unknown
                 {rar::test::FakeReply::kAnswer, R"({"next_part": "part_2"})"},
                 {rar::test::FakeReply::kAnswer, R"({"done": true})"}});
  EndpointOptions e;
  e.base_url = server.base_url();
  e.model = "fake-vlm";
  e.api_key_env = "";
  e.backoff_initial_s = 0.01;
  e.timeout_s = 20;
  VlmClient client(e, {}, tmp.path() / "work");

  Item item;
  item.category = "Toy";
  item.name = "chain";
  item.parts_ct = 3;
  item.connections = {{0, 1}, {1, 2}};
  // A rendered frame stands in for the manual page so the test needs no PDF.
  WorldConfig wc;
  wc.parts = 3;
  World preview(wc);
  SceneRenderer renderer(256, 256);
  write_file_atomic(tmp.path() / "page.png", renderer.render_png(preview, "manual"));

  ClosedLoopMaterial m;
  m.prompt_file = std::filesystem::path(RAR_SOURCE_DIR) / "prompts" / "sim_next_part.txt";
  m.manual_pages = {tmp.path() / "page.png"};
  m.screenshot_dir = tmp.path() / "shots";
  VlmChooser chooser(client, item, m, 320, 320);
  const Episode ep = run_episode(item, chooser, item.connections, "closed_loop", EpisodeConfig{});

  EXPECT_EQ(ep.outcome, "success") << ep.stop_reason;
  ASSERT_EQ(ep.steps.size(), 3u);
  EXPECT_EQ(ep.steps[2].part, 2);
  ASSERT_EQ(ep.chooser_errors.size(), 3u);
  EXPECT_NE(ep.chooser_errors[0].error.find("already placed"), std::string::npos);
  EXPECT_NE(ep.chooser_errors[1].error.find("no JSON"), std::string::npos);
  EXPECT_NE(ep.chooser_errors[2].error.find("unknown part 42"), std::string::npos);
  EXPECT_EQ(ep.action_count(), 6);
  // All parts placed after six replies: the loop did not ask for the seventh.
  EXPECT_EQ(server.request_count(), 6);
  EXPECT_EQ(server.invalid_count(), 0);
  EXPECT_EQ(chooser.stats().requests, 6);
  EXPECT_TRUE(std::filesystem::exists(tmp.path() / "shots" / "screenshot-005.png"));
  const auto seen = server.requests();
  ASSERT_FALSE(seen.empty());
  EXPECT_NE(seen.back().user_text.find("Placed so far, in order: 0, 1"), std::string::npos)
      << seen.back().user_text;
  EXPECT_NE(seen.back().user_text.find("Not yet placed: 2"), std::string::npos);
}

// closed_loop_material: the item's own manual (the first max_pages pages), its overview and
// the template, or a DataError naming the item or the template.
TEST(ClosedLoopMaterial, TheItemsOwnManualItsOverviewAndTheTemplate) {
  rar::test::TempDir tmp;
  Item none;
  none.category = "Toy";
  none.name = "none";
  none.parts_ct = 2;
  try {
    closed_loop_material(none, tmp.path() / "work", {}, 0, tmp.path() / "shots");
    ADD_FAILURE() << "no DataError for an item without a manual";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("item Toy/none: no readable manual pages"),
              std::string::npos)
        << e.what();
  }

  RAR_REQUIRE_REAL_DATA(root);
  const Dataset ds = Dataset::load(root);
  const Item* item = ds.find("Bench/applaro");
  ASSERT_NE(item, nullptr);
  const ClosedLoopMaterial all =
      closed_loop_material(*item, tmp.path() / "work", {}, 0, tmp.path() / "shots");
  ASSERT_GT(all.manual_pages.size(), 2u);
  std::vector<std::string> warnings;
  const ClosedLoopMaterial two =
      closed_loop_material(*item, tmp.path() / "work", {}, 2, tmp.path() / "shots",
                           [&](const std::string& w) { warnings.push_back(w); });
  EXPECT_EQ(two.manual_pages,
            (std::vector<std::filesystem::path>{all.manual_pages[0], all.manual_pages[1]}));
  EXPECT_TRUE(warnings.empty()) << warnings.front();
  for (const auto& page : two.manual_pages) EXPECT_TRUE(std::filesystem::exists(page)) << page;
  EXPECT_TRUE(std::filesystem::exists(two.parts_overview)) << two.parts_overview;
  EXPECT_EQ(two.prompt_file, default_prompts_dir() / "sim_next_part.txt");
  EXPECT_EQ(two.screenshot_dir, tmp.path() / "shots");

  try {
    closed_loop_material(*item, tmp.path() / "work", tmp.path() / "no-prompts", 0,
                         tmp.path() / "shots");
    ADD_FAILURE() << "no DataError for a missing template";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("no-prompts/sim_next_part.txt not found"),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace rar::sim
