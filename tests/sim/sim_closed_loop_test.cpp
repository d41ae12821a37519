// The closed loop against the fake OpenAI-compatible server (the project's one test
// double): replies naming placed, unknown or unreadable parts are counted as errors, not
// crashes, and the robot still assembles what the valid replies name.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <stdexcept>

#include "fake_vlm_server.hpp"
#include "rar/parse.hpp"
#include "rar/results.hpp"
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
  // How it was read, as results lines name parse strategies.
  EXPECT_EQ(parse_next_part(R"({"next_part": 3})").parse_strategy, "strict");
  EXPECT_EQ(parse_next_part("```json\n{\"done\": true}\n```").parse_strategy, "fenced");
  EXPECT_EQ(parse_next_part(R"(I pick {"next_part": 1} now)").parse_strategy, "balanced");
  EXPECT_EQ(parse_next_part("part 3 please").parse_strategy, "none");
}

// A reply cut at the token limit (what a schema-bound small model leaves after padding
// with whitespace): the value it completed is read; one it did not complete is not.
TEST(ParseNextPart, SalvagesWhatACutReplyCompleted) {
  const Choice done = parse_next_part("{\"done\"\n\n  \t\t\t:\n  true,");
  EXPECT_TRUE(done.done) << done.error;
  const Choice part = parse_next_part("{\"next_part\" : 12,\n \"do");
  EXPECT_TRUE(part.error.empty()) << part.error;
  EXPECT_EQ(part.part, 12);
  EXPECT_EQ(part.parse_strategy, "partial");
  EXPECT_FALSE(parse_next_part("{\"next_part\": 1").error.empty()) << "1 may be 12, cut";
  EXPECT_EQ(parse_next_part("{\"done\": false, \"next_pa").error,
            "the reply was cut before its \"next_part\"");
  EXPECT_FALSE(parse_next_part("{\"done\": tr").error.empty());
  EXPECT_FALSE(parse_next_part("{\"next_part\": \"leg\",").error.empty());
}

// Braces inside JSON strings do not end or open the object (rar::parse_object_answer).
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
  // Every question is kept with what became of it, in the order asked.
  ASSERT_EQ(ep.questions.size(), 6u);
  const std::vector<std::string> outcomes{"part", "error", "error", "part", "error", "part"};
  for (std::size_t i = 0; i < outcomes.size(); ++i) {
    EXPECT_EQ(ep.questions[i].outcome, outcomes[i]) << i;
    ASSERT_TRUE(ep.questions[i].answer) << i;
  }
  EXPECT_EQ(ep.questions[2].error, ep.chooser_errors[1].error);
  EXPECT_EQ(ep.questions[2].answer->parse_strategy, "none");
  EXPECT_EQ(ep.questions[5].part, 2);
  EXPECT_TRUE(ep.questions[5].valid);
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

// The chooser asks through rar::ask_model, the methods' one path: each question of the
// episode carries the same typed records as a results line (AnswerRecord: usage, list
// price, parse strategy, request hash, cache hit; RequestRecord: the prompt as sent), the
// episode log round-trips them through their one to_json / from_json, and a second
// identical run is answered from the response cache, except what the cache never keeps (a
// failed request, an answer cut at max_tokens), which reaches the server again.
TEST(ClosedLoop, QuestionsAreTypedAnswersAndASecondRunHitsTheCache) {
  using rar::test::FakeReply;
  rar::test::TempDir tmp;
  rar::test::FakeExpectations expect;
  expect.images = 1;  // the screenshot only
  rar::test::FakeVlmServer server(expect);
  // Cut in half by the fake server (finish_reason length): {"next_part": 2, "do
  const std::string cut_prefix = R"({"next_part": 2, "do)";
  std::string cut_text = cut_prefix + R"(ne": false})";
  cut_text += std::string(2 * cut_prefix.size() - cut_text.size(), ' ');
  const FakeReply refused{FakeReply::kStatus400, "no such thing"};
  const FakeReply cut{FakeReply::kLength, cut_text};
  server.script({refused,                                                          // step 0
                 {FakeReply::kAnswer, R"({"next_part": 0, "done": false})"},       // step 0
                 {FakeReply::kAnswer, "Next:\n```json\n{\"next_part\": 0}\n```"},  // placed
                 {FakeReply::kAnswer, R"(I pick {"next_part": "part_1", "done": false})"},
                 cut,                                                             // step 2
                 {FakeReply::kAnswer, R"({"next_part": null, "done": true})"}});  // step 3
  EndpointOptions e;
  e.base_url = server.base_url();
  e.model = "fake-vlm";
  e.api_key_env = "";
  e.backoff_initial_s = 0.01;
  e.timeout_s = 20;
  e.prices["fake-vlm"] = Price{2.0, 8.0};
  CacheOptions cache;
  cache.path = tmp.path() / "cache.sqlite";

  Item item;
  item.category = "Toy";
  item.name = "chain";
  item.parts_ct = 4;
  item.connections = {{0, 1}, {1, 2}, {2, 3}};
  ClosedLoopMaterial m;
  m.prompt_file = default_prompts_dir() / "sim_next_part.txt";
  m.response_format_file = default_prompts_dir() / "sim_next_part_format.json";
  m.screenshot_dir = tmp.path() / "shots";
  auto run = [&] {
    VlmClient client(e, cache, tmp.path() / "work");
    VlmChooser chooser(client, item, m, 320, 320);  // wide enough for the caption's number
    return run_episode(item, chooser, item.connections, "closed_loop", EpisodeConfig{});
  };

  const Episode first = run();
  EXPECT_EQ(server.request_count(), 6);
  EXPECT_EQ(server.invalid_count(), 0);
  EXPECT_EQ(first.outcome, "partial") << first.stop_reason;
  ASSERT_EQ(first.steps.size(), 3u);
  ASSERT_EQ(first.questions.size(), 6u);
  const std::vector<std::string> outcome{"error", "part", "error", "part", "part", "done"};
  const std::vector<int> step{0, 0, 1, 1, 2, 3}, part{-1, 0, 0, 1, 2, -1};
  const std::vector<std::string> strategy{"", "strict", "fenced", "balanced", "partial", "strict"};
  for (std::size_t i = 0; i < first.questions.size(); ++i) {
    SCOPED_TRACE(i);
    const Question& q = first.questions[i];
    EXPECT_EQ(q.outcome, outcome[i]);
    EXPECT_EQ(q.step, step[i]);
    EXPECT_EQ(q.part, part[i]);
    ASSERT_TRUE(q.answer && q.request);
    const AnswerRecord& a = *q.answer;
    EXPECT_EQ(a.model, "fake-vlm");
    EXPECT_EQ(a.parse_strategy, strategy[i]);
    EXPECT_FALSE(a.cached);
    EXPECT_EQ(a.request_hash.size(), 64u);
    ASSERT_TRUE(a.params);
    EXPECT_EQ(a.params->max_tokens, 4096);
    EXPECT_GE(a.attempts, 1);
    // The request as sent: the prompt's text, then this question's screenshot.
    EXPECT_EQ(q.request->images, 1);
    EXPECT_EQ(q.request->retrieved, std::vector<std::string>{"Toy/chain"});
    ASSERT_EQ(q.request->prompt.size(), 1u);
    ASSERT_EQ(q.request->prompt[0].parts.size(), 2u);
    EXPECT_NE(q.request->prompt[0].parts[0].text.find("Toy \"chain\""), std::string::npos);
    EXPECT_EQ(
        q.request->prompt[0].parts[1].image,
        std::filesystem::absolute(m.screenshot_dir / fmt::format("screenshot-{:03d}.png", i)));
    if (i == 0) {  // refused: no answer, the server's status, not billed
      EXPECT_EQ(a.http_status, 400);
      EXPECT_FALSE(a.raw_text);
      EXPECT_NE(q.error.find("vlm request failed"), std::string::npos) << q.error;
      continue;
    }
    EXPECT_GT(a.usage.prompt_tokens, 0);
    EXPECT_GT(a.usage.completion_tokens, 0);
    ASSERT_TRUE(a.cost_usd);
    EXPECT_DOUBLE_EQ(*a.cost_usd,
                     (a.usage.prompt_tokens * 2.0 + a.usage.completion_tokens * 8.0) / 1e6);
    ASSERT_TRUE(a.raw_text);
    EXPECT_GT(a.latency_s, 0);
    EXPECT_EQ(a.finish_reason, i == 4 ? "length" : "stop");
  }
  EXPECT_EQ(*first.questions[4].answer->raw_text, cut_prefix);
  EXPECT_EQ(first.questions[4].answer->partial, true);
  EXPECT_TRUE(first.questions[1].valid && first.questions[3].valid && first.questions[4].valid);
  EXPECT_EQ(first.questions[2].error, "part 0 is already placed");
  // Each question's screenshot differs (its caption numbers it), so asking again after the
  // error at step 1 was a new request, not the cached answer to the one before.
  EXPECT_NE(first.questions[2].answer->request_hash, first.questions[3].answer->request_hash);

  // The log holds the same records and reads back into them.
  const auto log = tmp.path() / "Toy_chain.episode.json";
  write_file_atomic(log, episode_log_json(first));
  const EpisodeLogSummary back = read_episode_log(log);
  ASSERT_EQ(back.questions.size(), first.questions.size());
  for (std::size_t i = 0; i < back.questions.size(); ++i) {
    SCOPED_TRACE(i);
    const Question &q = back.questions[i], &was = first.questions[i];
    EXPECT_EQ(q.outcome, was.outcome);
    EXPECT_EQ(q.step, was.step);
    EXPECT_EQ(q.part, was.part);
    EXPECT_EQ(q.valid, was.valid);
    EXPECT_EQ(q.error, was.error);
    ASSERT_TRUE(q.answer && q.request);
    EXPECT_EQ(q.answer->to_json(), was.answer->to_json());
    EXPECT_EQ(q.request->to_json(), was.request->to_json());
  }

  // The same run again: what the cache kept comes from it, at no latency and the same list
  // price; the refused request and the cut answer reach the server again.
  server.script({refused, cut});
  const Episode second = run();
  EXPECT_EQ(server.request_count(), 6 + 2);
  EXPECT_EQ(server.invalid_count(), 0);
  EXPECT_EQ(second.outcome, first.outcome);
  ASSERT_EQ(second.questions.size(), first.questions.size());
  for (std::size_t i = 0; i < second.questions.size(); ++i) {
    SCOPED_TRACE(i);
    const AnswerRecord &a = *second.questions[i].answer, &was = *first.questions[i].answer;
    EXPECT_EQ(second.questions[i].outcome, first.questions[i].outcome);
    EXPECT_EQ(a.request_hash, was.request_hash);
    EXPECT_EQ(a.raw_text, was.raw_text);
    const bool kept = i != 0 && i != 4;
    EXPECT_EQ(a.cached, kept);
    if (!kept) continue;
    EXPECT_EQ(a.latency_s, 0);
    EXPECT_EQ(a.cost_usd, was.cost_usd);
    EXPECT_EQ(a.usage.prompt_tokens, was.usage.prompt_tokens);
  }
}

// A log without questions (a plan's, or one written before they were recorded) reads with
// none; a question whose answer is mistyped is a DataError naming the file and the field.
TEST(EpisodeLog, QuestionsAreOptionalAndCheckedWhenPresent) {
  rar::test::TempDir tmp;
  Item item;
  item.category = "Toy";
  item.name = "pair";
  item.parts_ct = 2;
  item.connections = {{0, 1}};
  const Episode ep = run_plan(item, ground_truth_plan(item), EpisodeConfig{});
  const std::string text = episode_log_json(ep);
  EXPECT_EQ(text.find("\"questions\""), std::string::npos);
  const auto log = tmp.path() / "plan.episode.json";
  write_file_atomic(log, text);
  EXPECT_TRUE(read_episode_log(log).questions.empty());
  EXPECT_EQ(read_episode_log(log).steps.size(), 2u);

  nlohmann::json j = nlohmann::json::parse(text);
  j["questions"] = nlohmann::json::array({{{"step", 0},
                                           {"outcome", "part"},
                                           {"part", 0},
                                           {"valid", true},
                                           {"answer", {{"model", "m"}, {"usage", "many"}}}}});
  write_file_atomic(log, j.dump());
  try {
    read_episode_log(log);
    ADD_FAILURE() << "a mistyped answer was read";
  } catch (const DataError& e) {
    EXPECT_EQ(std::string(e.what()),
              log.string() + ": questions[0].answer: field 'usage': expected an object");
  }
  j["questions"][0]["outcome"] = "maybe";
  write_file_atomic(log, j.dump());
  EXPECT_THROW(read_episode_log(log), DataError);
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
