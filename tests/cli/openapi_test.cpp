// Every request body rar-eval sends is valid against OpenAI's published OpenAPI document
// (CreateChatCompletionRequest), for every method of the registry and the settings that
// shape a body: streaming, --no-json-schema, --max-tokens-field max_completion_tokens,
// --seed and --detail, and --samples with a seed (seed + sample index). The bodies are those the
// fake server received over HTTP from the binary; a deliberately broken body must fail, so the
// validator is known to reject.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <set>
#include <string>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "openapi_check.hpp"
#include "rar/methods.hpp"
#include "support.hpp"

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using rar::test::shell_quoted;

struct Variant {
  std::string name, flags;
};

// Its name in test names and failure messages (not its bytes).
void PrintTo(const Variant& v, std::ostream* os) { *os << v.name; }

class OpenApiBodies : public ::testing::TestWithParam<Variant> {};

TEST_P(OpenApiBodies, EveryMethodsBodyIsValidAgainstTheDocument) {
  RAR_REQUIRE_OPENAPI(doc);
  rar::test::FixtureDataset fixture;
  rar::test::TempDir tmp;
  rar::test::FakeVlmServer server;
  auto r = rar::test::rar_eval(
      "--data " + shell_quoted(fixture.root()) + " --work " + shell_quoted(tmp.path() / "work") +
      " run --method all --rag-retriever thumbnail --rag-query overview --items Chair/small "
      "--base-url " +
      server.base_url() + " --model fake-vlm --api-key-env '' --no-cache --progress plain --out " +
      shell_quoted(tmp.path() / "out") + " " + GetParam().flags);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::vector<json> bodies;
  std::set<std::string> user_texts;
  for (const auto& seen : server.requests()) {
    if (seen.body.value("max_tokens", json(0)) == json(1)) continue;  // the pre-flight probe
    ASSERT_TRUE(seen.valid) << seen.problem;
    bodies.push_back(seen.body);
    user_texts.insert(seen.user_text);
  }
  // One request per method of the registry (one k, one scope) and sample, each method a
  // different prompt.
  const std::size_t samples = GetParam().flags.find("--samples 3") != std::string::npos ? 3 : 1;
  EXPECT_EQ(bodies.size(), rar::method_registry().size() * samples);
  EXPECT_EQ(user_texts.size(), rar::method_registry().size());
  std::set<long> seeds;
  for (const json& b : bodies)
    if (b.contains("seed")) seeds.insert(b["seed"].get<long>());
  if (samples == 3) EXPECT_EQ(seeds, (std::set<long>{7, 8, 9}));  // seed + sample index
  auto v = rar::test::validate_openapi("CreateChatCompletionRequest", bodies, tmp.path() / "bodies",
                                       GetParam().name);
  EXPECT_EQ(v.exit_code, 0) << v.out;
  EXPECT_NE(
      v.out.find(std::to_string(bodies.size()) + " of " + std::to_string(bodies.size()) + " valid"),
      std::string::npos)
      << v.out;
  // What each variant changes is in the bodies validated.
  for (const json& b : bodies) {
    const std::string& f = GetParam().flags;
    EXPECT_EQ(b.contains("stream"), f.find("--stream") != std::string::npos) << b.dump();
    EXPECT_EQ(b.contains("response_format"), f.find("--no-json-schema") == std::string::npos);
    if (b.contains("response_format"))  // the tree task's recursive schema, or connections'
      EXPECT_EQ(b["response_format"]["json_schema"]["name"],
                f.find("--task tree") != std::string::npos ? "assembly_tree" : "connections");
    EXPECT_EQ(b.contains("max_completion_tokens"),
              f.find("max_completion_tokens") != std::string::npos);
    EXPECT_EQ(b.contains("seed"), f.find("--seed") != std::string::npos);
    EXPECT_EQ(b.contains("reasoning_effort"), f.find("--reasoning-effort") != std::string::npos);
    for (const json& m : b["messages"])
      if (m["content"].is_array())
        for (const json& p : m["content"])
          if (p["type"] == "image_url")
            EXPECT_EQ(p["image_url"]["detail"],
                      f.find("--detail high") != std::string::npos ? "high" : "auto");
  }
}

INSTANTIATE_TEST_SUITE_P(
    Variants, OpenApiBodies,
    ::testing::Values(Variant{"default", ""}, Variant{"stream", "--stream"},
                      Variant{"tree-task", "--task tree --stream"},
                      Variant{"other-fields",
                              "--no-json-schema --max-tokens-field max_completion_tokens "
                              "--seed 7 --detail high"},
                      Variant{"samples", "--samples 3 --seed 7"},
                      Variant{"reasoning",
                              "--reasoning-effort high --max-tokens-field max_completion_tokens "
                              "--seed 3"}),
    [](const auto& info) {
      std::string n = info.param.name;
      for (char& c : n)
        if (c == '-') c = '_';
      return n;
    });

// The validator rejects what the document does not allow: a body rar-eval could send if
// it had a bug (a role the API has not got, a temperature as text, an image part without
// its URL, a stream_options without stream is allowed, so not that).
TEST(OpenApiValidator, ABrokenBodyFails) {
  RAR_REQUIRE_OPENAPI(doc);
  rar::test::TempDir tmp;
  const json good = json::parse(R"({"model": "m", "temperature": 0, "max_tokens": 10,
      "messages": [{"role": "user", "content": [{"type": "text", "text": "hi"},
       {"type": "image_url", "image_url": {"url": "data:image/png;base64,AAAA", "detail": "low"}}]}]})");
  auto ok = rar::test::validate_openapi("CreateChatCompletionRequest", {good}, tmp.path(), "good");
  EXPECT_EQ(ok.exit_code, 0) << ok.out;
  json role = good, temperature = good, image = good, detail = good, messages = good, effort = good;
  effort["reasoning_effort"] = "extreme";
  role["messages"][0]["role"] = "robot";
  temperature["temperature"] = "cold";
  image["messages"][0]["content"][1]["image_url"].erase("url");
  detail["messages"][0]["content"][1]["image_url"]["detail"] = "medium";
  messages.erase("messages");
  for (const json& bad : {role, temperature, image, detail, messages, effort}) {
    auto r = rar::test::validate_openapi("CreateChatCompletionRequest", {bad}, tmp.path(), "bad");
    EXPECT_EQ(r.exit_code, 1) << bad.dump() << "\n" << r.out;
    EXPECT_NE(r.out.find("0 of 1 valid"), std::string::npos) << r.out;
  }
  // An unknown schema name is a usage error, not a pass.
  auto unknown = rar::test::validate_openapi("NoSuchSchema", {good}, tmp.path(), "x");
  EXPECT_EQ(unknown.exit_code, 2) << unknown.out;
  EXPECT_NE(unknown.out.find("no schema 'NoSuchSchema'"), std::string::npos) << unknown.out;
}

}  // namespace
