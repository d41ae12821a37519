// The closed loop against the fake OpenAI-compatible server (the project's one test
// double): replies naming placed, unknown or unreadable parts are counted as errors, not
// crashes, and the robot still assembles what the valid replies name.
#include <gtest/gtest.h>

#include "fake_vlm_server.hpp"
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

}  // namespace
}  // namespace rar::sim
