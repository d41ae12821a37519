// rar-eval run / merge end to end against the fake server over HTTP: every method, faults,
// resume after SIGKILL, SIGTERM, shards, config files, the key. On the fixture dataset
// (tests/fixture_dataset.hpp), which every machine has: nothing here depends on the real
// figures, and the real data is run end to end by tests/llama and tests/cli.
//
// Timing: these tests run beside builds on two cores (ctest -j2), where an ordinary request
// can take a second. No wall-clock figure decides a test unless time is what it tests, and
// then with a margin of 10x or more: the request timeout is 5 s where a slow fault waits
// 60 s, and a run is killed while each of its answers takes 1 s at the server. A dead
// endpoint is a test::DeadPort, held for the test's life.
#include "rar/runner.hpp"

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <thread>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "rar/assets.hpp"
#include "rar/dir_lock.hpp"
#include "rar/predictors.hpp"
#include "rar/util.hpp"
#include "sqlite_fault.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using test::FakeReply;
using test::FakeVlmServer;

// Two items of each fixture category, each with two peers of its own category (for
// rag-images within, k = 2) and five of all.
const char* kItems = "Chair/tiny,Chair/small,Table/mini,Table/low";
const char* kKeyEnv = "RAR_RUNNER_TEST_KEY";
const char* kKey = "sk-runner-test-0f1e2d3c4b5a69788796";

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

class RunnerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    data = fixture.root();
    ::setenv(kKeyEnv, kKey, 1);
    server.set_expectations({.api_key = std::string(kKey)});
  }
  // The common part of every command line; `extra` adds flags.
  std::string args(const fs::path& out, const std::string& extra) const {
    return "--data '" + data.string() + "' --work '" + work.string() + "' run --items " + kItems +
           " --base-url " + server.base_url() + " --model fake-vlm --api-key-env " + kKeyEnv +
           " --rag-retriever thumbnail --rag-query overview --progress plain --backoff-initial "
           "0.01 --backoff-max 0.05 --cache '" +
           (tmp.path() / "cache.sqlite").string() + "' --out '" + out.string() + "' " + extra;
  }

  test::FixtureDataset fixture;
  fs::path data;
  test::TempDir tmp;
  fs::path work = tmp.path() / "work";  // the derived assets of this test alone
  FakeVlmServer server;
};

TEST_F(RunnerTest, EveryMethodEndToEnd) {
  fs::path out = tmp.path() / "all";
  auto r = test::rar_eval(args(out, "--method all,chain --k 1,2 --retrieval within,cross"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(server.invalid_count(), 0);
  for (const auto& s : server.requests()) EXPECT_TRUE(s.valid) << s.problem;

  std::vector<json> lines = item_lines(out / "results.jsonl");
  // Every method of the registry, times 2 k and 2 scopes where it takes them, and chain,
  // over 4 items (zero-shot, cover-page, 4 rag-images configs, full-manual, oracle, ...).
  std::size_t vlm_configs = 0;
  for (const MethodSpec& m : method_registry())
    vlm_configs += (m.takes_k ? 2 : 1) * (m.takes_scope ? 2 : 1);
  ASSERT_EQ(lines.size(), (vlm_configs + 1) * 4);
  int vlm_lines = 0;
  std::multiset<int> sent_images, server_images;
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "ok") << l.dump();
    EXPECT_EQ(l["version"], kResultsFormatVersion);
    if (l.value("offline", false)) continue;
    ++vlm_lines;
    // Two configs can build the same request (rag-images within and cross retrieving the
    // same item): the later one is then a cache hit and never reaches the server.
    if (!l["cached"].get<bool>()) sent_images.insert(l["images"].get<int>());
    EXPECT_EQ(l["parse_strategy"], "strict");
    EXPECT_EQ(l["model"], "fake-vlm");
    EXPECT_EQ(l["request_hash"].get<std::string>().size(), 64u);
    std::string m = l["method"];
    if (m == "zero-shot" || m == "oracle") EXPECT_EQ(l["images"], 1) << m;
    if (m == "cover-page") EXPECT_EQ(l["images"], 2);
    if (m == "full-manual") EXPECT_GT(l["images"].get<int>(), 2);
    if (m == "rag-images") EXPECT_EQ(l["retrieved"].size(), l["k"].get<size_t>());
    if (m == "oracle") EXPECT_EQ(l["metrics"]["f1"], 1.0);  // the fake echoes the truth
  }
  for (const auto& s : server.requests()) server_images.insert(s.images);
  EXPECT_EQ(vlm_lines, static_cast<int>(vlm_configs * 4));
  EXPECT_EQ(sent_images, server_images);  // what results say was sent is what arrived

  std::string tables = read_file(out / "tables.md");
  for (const char* id :
       {"zero-shot", "cover-page", "rag-images/k=2/cross", "full-manual", "oracle", "chain"})
    EXPECT_NE(tables.find(id), std::string::npos) << id;
  EXPECT_TRUE(fs::exists(out / "summary.json"));

  // The key appears in no file and no log line.
  EXPECT_EQ(r.out.find(kKey), std::string::npos);
  for (const auto& e : fs::recursive_directory_iterator(tmp.path()))  // the work dir too
    if (e.is_regular_file() && e.file_size() < (64u << 20))
      EXPECT_EQ(read_file(e.path()).find(kKey), std::string::npos) << e.path();

  // A second run finds everything finished and asks nothing.
  int before = server.request_count();
  auto again = test::rar_eval(args(out, "--method all,chain --k 1,2 --retrieval within,cross"));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(server.request_count(), before);
  EXPECT_EQ(read_file(out / "tables.md"), tables);
}

TEST_F(RunnerTest, FaultsEndOkAfterRetryOrRecordedFailed) {
  server.script({{FakeReply::kStatus429, "", 0, 0},
                 {FakeReply::kStatus500},
                 {FakeReply::kDrop},
                 {FakeReply::kTruncated},
                 {FakeReply::kHtml},
                 {FakeReply::kEmptyChoices},
                 {FakeReply::kSlow, "", 0, 60}});  // outlasts the 5 s timeout 12 times over
  fs::path out = tmp.path() / "faults";
  // An ordinary answer takes milliseconds (a second on a loaded machine): far inside the
  // timeout, so that only the scripted faults cost an attempt.
  auto r =
      test::rar_eval(args(out, "--method zero-shot --concurrency 1 --timeout 5 --max-retries 8"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  int attempts = 0;
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "ok") << l.dump();
    attempts += l["attempts"].get<int>();
  }
  EXPECT_EQ(attempts, 4 + 7);  // every fault cost exactly one extra attempt

  // Faults that do not heal: a refused request and a cut answer are recorded, not lost,
  // and neither is final: the exit code says the run is not done.
  server.script({{FakeReply::kStatus400}, {FakeReply::kLength}});
  fs::path out2 = tmp.path() / "failed";
  auto r2 = test::rar_eval(args(out2, "--method cover-page --concurrency 1 --no-cache"));
  ASSERT_EQ(r2.exit_code, 1) << r2.out;
  EXPECT_NE(r2.out.find("API errors 1"), std::string::npos) << r2.out;
  EXPECT_NE(r2.out.find("truncated 1"), std::string::npos) << r2.out;
  lines = item_lines(out2 / "results.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  std::map<std::string, int> status;
  for (const json& l : lines) ++status[l["status"]];
  EXPECT_EQ(status["api_error"], 1);
  EXPECT_EQ(status["truncated"], 1);
  EXPECT_EQ(status["ok"], 2);
  for (const json& l : lines) {
    if (l["status"] == "api_error")
      EXPECT_NE(l["reason"].get<std::string>().find("HTTP 400"), std::string::npos);
    if (l["status"] == "truncated") {
      EXPECT_EQ(l["finish_reason"], "length");
      EXPECT_NE(l["reason"].get<std::string>().find("finish_reason length"), std::string::npos);
    }
  }
  // Resuming asks both again, and only them.
  int before = server.request_count();
  auto r3 = test::rar_eval(args(out2, "--method cover-page --no-cache"));
  ASSERT_EQ(r3.exit_code, 0) << r3.out;
  EXPECT_EQ(server.request_count(), before + 2);
  ResultsFile res = read_results(out2 / "results.jsonl");
  int ok = 0;
  for (const auto& [k, l] : res.lines) ok += l.status == Status::kOk;
  EXPECT_EQ(ok, 4);
}

// docs/RELIABILITY.md: a server's error body that is not UTF-8 becomes an ASCII excerpt in
// the line's reason, and other text that is not UTF-8 (here the prompt's image paths, under a
// work dir whose name is not UTF-8) is written as U+FFFD: every line is written, and reads
// back as JSON.
TEST_F(RunnerTest, TextThatIsNotUtf8IsWrittenNotLost) {
  work = tmp.path() / "work-\xff\xfe";
  server.script({{FakeReply::kStatus400, "refused \xff\xfe\x01 \xc3\x28"}});
  fs::path out = tmp.path() / "utf8";
  auto r = test::rar_eval(args(out, "--method zero-shot --concurrency 1 --no-cache"));
  EXPECT_EQ(r.exit_code, 1) << r.out;                           // the one API error is not final
  std::vector<json> lines = item_lines(out / "results.jsonl");  // json::parse is strict UTF-8
  ASSERT_EQ(lines.size(), 4u) << r.out;
  std::map<std::string, int> status;
  for (const json& l : lines) {
    ++status[l["status"]];
    if (l["status"] == "api_error") {
      const std::string reason = l["reason"];
      EXPECT_NE(reason.find("refused ??  ?("), std::string::npos) << reason;
      for (char c : reason) EXPECT_LT(static_cast<unsigned char>(c), 0x80) << reason;
    } else {
      EXPECT_NE(l["prompt"].dump().find("work-\xEF\xBF\xBD"), std::string::npos) << l["prompt"];
    }
  }
  EXPECT_EQ(status["api_error"], 1);
  EXPECT_EQ(status["ok"], 3);
}

// A reasoning model that spends the whole budget thinking answers nothing: the line is
// truncated (not a parse error) and says so; reasoning_effort is recorded and fingerprinted
// (resuming without it is refused), the reasoning tokens are in the line's usage.
TEST_F(RunnerTest, ABudgetSpentOnReasoningIsTruncatedAndSaysSo) {
  server.script(
      {{FakeReply::kReasoningLength}, {.kind = FakeReply::kAnswer, .reasoning_tokens = 50}});
  fs::path out = tmp.path() / "reasoning";
  auto r = test::rar_eval(
      args(out, "--method oracle --concurrency 1 --no-cache --reasoning-effort high"));
  EXPECT_EQ(r.exit_code, 0) << r.out;
  for (const auto& s : server.requests()) {
    if (s.body.value("max_tokens", json(0)) == json(1)) continue;  // the pre-flight probe
    EXPECT_TRUE(s.valid) << s.problem;
    EXPECT_EQ(s.body.value("reasoning_effort", ""), "high") << s.body.dump();
  }
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  int truncated = 0, with_reasoning = 0;
  for (const json& l : lines) {
    EXPECT_EQ(l["params"].value("reasoning_effort", ""), "high") << l.dump();
    const long reasoning = l["usage"].value("reasoning_tokens", 0L);
    with_reasoning += reasoning > 0;
    if (l["status"] == "truncated") {
      ++truncated;
      EXPECT_EQ(reasoning, 4096);
      EXPECT_NE(l["reason"].get<std::string>().find(
                    "the budget went to reasoning (4096 reasoning tokens of 4096)"),
                std::string::npos)
          << l["reason"];
    } else {
      EXPECT_EQ(l["status"], "ok") << l.dump();
    }
  }
  EXPECT_EQ(truncated, 1);
  EXPECT_EQ(with_reasoning, 2);
  EXPECT_NE(r.out.find("were reasoning tokens"), std::string::npos) << r.out;
  const ResultsFile res = read_results(out / "results.jsonl");
  ASSERT_EQ(res.runs.size(), 1u);
  EXPECT_EQ(res.runs[0].fingerprints.at("oracle").settings.value("reasoning_effort", ""), "high");
  // Another effort is another question: resuming without it is refused.
  auto other = test::rar_eval(args(out, "--method oracle --no-cache"));
  EXPECT_NE(other.exit_code, 0) << other.out;
  EXPECT_NE(other.out.find("reasoning_effort"), std::string::npos) << other.out;
}

// The figures of the line "estimate: N requests, P prompt tokens (...)" the run prints.
std::pair<long, long> printed_estimate(const std::string& out) {
  const std::size_t at = out.find("estimate: ");
  if (at == std::string::npos) return {-1, -1};
  long requests = -1, prompt = -1;
  std::sscanf(out.c_str() + at, "estimate: %ld requests, %ld prompt tokens", &requests, &prompt);
  return {requests, prompt};
}

// Before the first request the run says how many requests it will send and how many
// prompt tokens they hold; with --detail low (85 tokens an image, which the fake server
// counts too) the estimate is compared with what the server reports.
TEST_F(RunnerTest, TheEstimateCountsTheRequestsAndTheirPromptTokens) {
  fs::path out = tmp.path() / "estimate";
  auto r = test::rar_eval(args(out, "--method zero-shot,rag-images --k 2 --no-cache --detail low"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto [requests, prompt] = printed_estimate(r.out);
  long sent = 0;
  for (const auto& s : server.requests()) sent += s.body.value("max_tokens", json(0)) != json(1);
  EXPECT_EQ(requests, sent) << r.out;
  long reported = 0;
  for (const json& l : item_lines(out / "results.jsonl"))
    reported += l["usage"]["prompt_tokens"].get<long>();
  // The fake counts the user text at 4 characters a token and 85 an image; the estimate
  // counts the same and the system message, the schema and the per-message overhead.
  ASSERT_GT(reported, 0);
  const double ratio = static_cast<double>(prompt) / static_cast<double>(reported);
  std::printf("estimate/fake-server prompt tokens: %ld / %ld = %.3f\n", prompt, reported, ratio);
  EXPECT_GE(ratio, 1.0) << r.out;
  EXPECT_LE(ratio, 3.0) << r.out;
  // A resume asks nothing: nothing to estimate.
  auto again =
      test::rar_eval(args(out, "--method zero-shot,rag-images --k 2 --no-cache --detail low"));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(printed_estimate(again.out).first, 0) << again.out;
}

// --max-cost: over the estimate the run does not start (unless --yes); started, it stops
// when the answers billed reach the cap (within one request's cost), exit 1, the run_end
// line says so, and a resume with a higher cap asks only the rest. The cap is on the whole
// run: what earlier invocations were billed counts.
TEST_F(RunnerTest, TheCostCapRefusesStopsAndResumes) {
  const fs::path cfg = tmp.path() / "prices.toml";
  std::ofstream(cfg) << "[prices.\"fake-vlm\"]\ninput_per_mtok = 1000\noutput_per_mtok = 4000\n";
  const std::string flags =
      "--config '" + cfg.string() + "' --method zero-shot,oracle --concurrency 1 --no-cache ";
  // What each pair costs, uncapped, in task order (config by config, items in order).
  auto full = test::rar_eval(args(tmp.path() / "full", flags));
  ASSERT_EQ(full.exit_code, 0) << full.out;
  const ResultsFile whole = read_results(tmp.path() / "full" / "results.jsonl");
  std::vector<double> costs;
  for (const char* config : {"zero-shot", "oracle"})
    for (const char* item : {"Chair/tiny", "Chair/small", "Table/mini", "Table/low"})
      costs.push_back(whole.find(config, item)->answer->cost_usd.value());
  const double cap = costs[0] + costs[1] + costs[2] - 1e-9;

  fs::path out = tmp.path() / "capped";
  const int before = server.request_count();
  auto refused = test::rar_eval(args(out, flags + fmt::format("--max-cost {}", cap)));
  EXPECT_EQ(refused.exit_code, 2) << refused.out;
  EXPECT_NE(refused.out.find("is above --max-cost"), std::string::npos) << refused.out;
  EXPECT_EQ(server.request_count(), before);  // no completion was asked

  auto capped = test::rar_eval(args(out, flags + fmt::format("--max-cost {} --yes", cap)));
  EXPECT_EQ(capped.exit_code, 1) << capped.out;
  EXPECT_NE(capped.out.find("stopped at the cost cap"), std::string::npos) << capped.out;
  ResultsFile res = read_results(out / "results.jsonl");
  ASSERT_EQ(res.lines.size(), 3u);  // the third reached the cap; the fourth was not sent
  double billed = 0;
  for (const auto& [key, line] : res.lines) billed += line.answer->cost_usd.value();
  EXPECT_GE(billed, cap);
  EXPECT_LT(billed - cap, costs[2]);  // within one request's cost
  ASSERT_EQ(res.run_ends.size(), 1u);
  EXPECT_DOUBLE_EQ(res.run_ends[0].stopped_at_cost_cap.value_or(0), cap);
  EXPECT_TRUE(res.run_ends[0].interrupted);

  // The same cap again: billed already counts, so it is refused.
  auto same = test::rar_eval(args(out, flags + fmt::format("--max-cost {}", cap)));
  EXPECT_EQ(same.exit_code, 2) << same.out;
  const int asked = server.request_count();
  auto resumed = test::rar_eval(args(out, flags + "--max-cost 1000"));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_EQ(server.request_count(), asked + 5);  // the 5 pairs left
  res = read_results(out / "results.jsonl");
  EXPECT_EQ(res.lines.size(), 8u);
  for (const auto& [key, line] : res.lines) EXPECT_EQ(line.status, Status::kOk);
}

// --concurrency auto through a 429 storm (at most 2 requests at once at the server): the
// run finishes, its run_end line keeps the limiter's history and the summary names the
// limit that bound the run. A malformed --concurrency is a usage error.
TEST_F(RunnerTest, AdaptiveConcurrencyRidesOutA429Storm) {
  server.set_rate_limit({.max_in_flight = 2, .retry_after = true, .retry_after_s = 0.05});
  server.set_delay(0.1);
  fs::path out = tmp.path() / "storm";
  auto r = test::rar_eval(args(out,
                               "--method zero-shot,oracle --no-cache --concurrency auto:6:1:8 "
                               "--max-retries 20"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_GT(server.status_429_count(), 0);
  EXPECT_NE(r.out.find("rate: adaptive concurrency 6 -> "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("the limit that bound the run"), std::string::npos) << r.out;
  const ResultsFile res = read_results(out / "results.jsonl");
  EXPECT_EQ(res.lines.size(), 8u);
  ASSERT_EQ(res.run_ends.size(), 1u);
  const json& rate = res.run_ends[0].rate;
  ASSERT_TRUE(rate.is_object()) << r.out;
  EXPECT_EQ(rate["start"], 6);
  EXPECT_EQ(rate["status_429"], server.status_429_count());
  EXPECT_GE(rate["cuts"].get<int>(), 1);
  EXPECT_GE(rate["history"].size(), 2u);
  EXPECT_EQ(res.runs[0].config["concurrency"], "auto:6:1:8");
  for (const char* bad : {"auto:0:1:2", "auto:9:1:8", "many", "2000", "auto:4"}) {
    auto b = test::rar_eval(
        args(tmp.path() / "bad", std::string("--method oracle --concurrency ") + bad));
    EXPECT_EQ(b.exit_code, 2) << bad << "\n" << b.out;
    EXPECT_NE(b.out.find("--concurrency"), std::string::npos) << b.out;
  }
}

// A cut answer never enters the response cache: a fresh --out with the same cache asks
// the server again instead of replaying it.
TEST_F(RunnerTest, CutAnswersAreNotCached) {
  server.script({{FakeReply::kLength}});
  auto r = test::rar_eval(args(tmp.path() / "a", "--method oracle --concurrency 1"));
  EXPECT_EQ(r.exit_code, 0) << r.out;
  int before = server.request_count();
  auto again = test::rar_eval(args(tmp.path() / "b", "--method oracle --concurrency 1"));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(server.request_count(), before + 1);  // 3 cache hits, the cut one asked again
  ResultsFile res = read_results(tmp.path() / "b" / "results.jsonl");
  int ok = 0;
  for (const auto& [k, l] : res.lines) ok += l.status == Status::kOk;
  EXPECT_EQ(ok, 4);
}

// A response cache that cannot be written (a full disk) costs nothing but the cache: every
// answer received is recorded and counted as billed, the reason is warned once, and a
// resume asks nothing again.
TEST_F(RunnerTest, AFailedCacheWriteKeepsEveryAnswer) {
  test::fail_cache_writes(tmp.path() / "cache.sqlite", "database or disk is full (injected)");
  fs::path out = tmp.path() / "nocache";
  auto r = test::rar_eval(args(out, "--method zero-shot"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "ok") << l.dump();
    EXPECT_FALSE(l["cached"].get<bool>());
  }
  EXPECT_NE(r.out.find("billed now: 4 answers from the server"), std::string::npos) << r.out;
  std::size_t first = r.out.find("database or disk is full (injected)");
  ASSERT_NE(first, std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("database or disk is full (injected)", first + 1), std::string::npos)
      << "warned more than once: " << r.out;
  const int asked = server.request_count();
  auto again = test::rar_eval(args(out, "--method zero-shot"));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(server.request_count(), asked);  // nothing billed twice
}

// A server that repeats the key, whole or masked, in an answer or an error: the results
// lines hold "[redacted]" instead, in raw_text and reason alike, and no file holds either.
TEST_F(RunnerTest, TheKeyAServerEchoesIsRedactedFromEveryLine) {
  const std::string key = kKey, masked = key.substr(0, 6) + "..." + key.substr(key.size() - 4);
  server.script({{.kind = FakeReply::kAnswer,
                  .text = R"({"connections": [[0, 1]]} sent with {key})",
                  .echo_key = true},
                 {.kind = FakeReply::kAnswer,
                  .text = "I cannot tell. (Your key {masked} and {key}.)",
                  .echo_key = true},
                 {.kind = FakeReply::kStatus400,
                  .text = "Incorrect API key provided: {masked}",
                  .echo_key = true}});
  fs::path out = tmp.path() / "echo";
  auto r = test::rar_eval(args(out, "--method zero-shot --concurrency 1 --no-cache"));
  EXPECT_EQ(r.exit_code, 1) << r.out;  // the refused pair is an api_error
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  std::map<std::string, std::string> by_status;
  for (const json& l : lines) {
    const std::string text = l.dump();
    EXPECT_EQ(text.find(key), std::string::npos) << text;
    EXPECT_EQ(text.find(masked), std::string::npos) << text;
    by_status[l["status"]] += l.value("raw_text", "") + "|" + l.value("reason", "") + "|";
  }
  EXPECT_NE(by_status["ok"].find(R"({"connections": [[0, 1]]} sent with [redacted])"),
            std::string::npos)
      << by_status["ok"];
  EXPECT_NE(by_status["parse_error"].find("Your key [redacted] and [redacted]."), std::string::npos)
      << by_status["parse_error"];
  EXPECT_NE(by_status["api_error"].find("Incorrect API key provided: [redacted]"),
            std::string::npos)
      << by_status["api_error"];
  EXPECT_EQ(r.out.find(key), std::string::npos);
  EXPECT_EQ(r.out.find(masked), std::string::npos);
  for (const auto& e : fs::recursive_directory_iterator(tmp.path()))
    if (e.is_regular_file() && e.file_size() < (64u << 20)) {
      const std::string bytes = read_file(e.path());
      EXPECT_EQ(bytes.find(key), std::string::npos) << e.path();
      EXPECT_EQ(bytes.find(masked), std::string::npos) << e.path();
    }
}

// The circuit breaker: N pairs in a row ending in api_error stop the run, keeping them.
TEST_F(RunnerTest, ConsecutiveApiErrorsStopTheRun) {
  server.script({{FakeReply::kStatus400}, {FakeReply::kStatus400}, {FakeReply::kStatus400}});
  fs::path out = tmp.path() / "breaker";
  auto r = test::rar_eval(
      args(out, "--method zero-shot --concurrency 1 --no-cache --max-consecutive-errors 2"));
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("2 pairs in a row ended in api_error"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("run the same command to resume"), std::string::npos) << r.out;
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 2u);
  // Resumed: the third scripted 400 meets the breaker's count from zero, the rest answer.
  auto again = test::rar_eval(args(out, "--method zero-shot --concurrency 1 --no-cache"));
  EXPECT_EQ(again.exit_code, 1) << again.out;  // one API error is left
  ResultsFile res = read_results(out / "results.jsonl");
  std::map<std::string, int> status;
  for (const auto& [k, l] : res.lines) ++status[to_string(l.status)];
  EXPECT_EQ(status["ok"], 3);
  EXPECT_EQ(status["api_error"], 1);
}

// A dead endpoint is found by the pre-flight in a moment, before the results file exists.
TEST_F(RunnerTest, PreflightFindsADeadEndpoint) {
  test::DeadPort dead;  // refuses connections until the test ends; nobody else can bind it
  std::string a = args(tmp.path() / "dead", "--method zero-shot");
  a = a.replace(a.find(server.base_url()), server.base_url().size(), dead.url());
  auto r = test::rar_eval(a);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("pre-flight"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(tmp.path() / "dead" / "results.jsonl"));
}

// A run's results.jsonl is read by `score` and `sim --results` through the one results
// reader: the same lines count as in the run's own tables.
TEST_F(RunnerTest, ScoreAndSimReadTheRunsResults) {
  fs::path out = tmp.path() / "read";
  auto r = test::rar_eval(args(out, "--method oracle,chain --no-cache"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string global = "--data '" + data.string() + "' --work '" + work.string() + "' ";
  auto s = test::rar_eval(global + "score --items " + kItems + " --floors none -p run='" +
                          (out / "results.jsonl").string() + "'");
  ASSERT_EQ(s.exit_code, 0) << s.out;
  // The fake server echoes the oracle's truth; chain is the offline floor.
  EXPECT_NE(s.out.find("| run:oracle | 1.000 | 1.000 | 1.000 | 100.0% |"), std::string::npos)
      << s.out;
  EXPECT_NE(s.out.find("| run:chain |"), std::string::npos) << s.out;

  auto several = test::rar_eval(global + "sim --item Chair/small --results '" +
                                (out / "results.jsonl").string() + "' --out '" +
                                (tmp.path() / "sim0").string() + "'");
  EXPECT_EQ(several.exit_code, 3) << several.out;
  EXPECT_NE(several.out.find("choose one with --run-config ("), std::string::npos) << several.out;
  EXPECT_NE(several.out.find("oracle"), std::string::npos) << several.out;
  auto sim = test::rar_eval(global + "sim --item Chair/small --results '" + out.string() +
                            "' --run-config oracle --out '" + (tmp.path() / "sim").string() + "'");
  ASSERT_EQ(sim.exit_code, 0) << sim.out;
  EXPECT_NE(sim.out.find("| Chair/small | 4 |"), std::string::npos) << sim.out;
  EXPECT_NE(sim.out.find("| Yes |"), std::string::npos) << sim.out;
}

// Starts rar-eval in the background; returns its pid.
pid_t spawn(const std::string& args, const fs::path& log) {
  pid_t pid = fork();
  if (pid == 0) {
    std::string cmd =
        std::string("exec '") + RAR_EVAL_BIN + "' " + args + " > '" + log.string() + "' 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return pid;
}

void wait_for_lines(const fs::path& results, std::size_t n) {
  for (int i = 0; i < 600; ++i) {
    if (fs::exists(results) && item_lines(results).size() >= n) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  FAIL() << "no progress in " << results;
}

TEST_F(RunnerTest, KillNineThenResumeGivesIdenticalTables) {
  const std::string methods = "--method zero-shot,cover-page,oracle --concurrency 2 --no-cache";
  fs::path whole = tmp.path() / "whole";
  ASSERT_EQ(test::rar_eval(args(whole, methods)).exit_code, 0);

  // 1 s per answer, two at a time: after the 4th line the 8 others take at least 4 s, in
  // which the test (polling every 50 ms) kills the run.
  server.set_delay(1.0);
  fs::path killed = tmp.path() / "killed";
  pid_t pid = spawn(args(killed, methods), tmp.path() / "killed.log");
  wait_for_lines(killed / "results.jsonl", 4);
  ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  std::size_t partial = item_lines(killed / "results.jsonl").size();
  EXPECT_LT(partial, 12u) << "the run finished before it was killed; nothing was tested";

  server.set_delay(0);
  auto resumed = test::rar_eval(args(killed, methods));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_NE(resumed.out.find("resuming"), std::string::npos);
  EXPECT_EQ(read_file(killed / "tables.md"), read_file(whole / "tables.md"));
  EXPECT_EQ(read_file(killed / "summary.json"), read_file(whole / "summary.json"));
}

// --samples 3 with a seed: three lines per pair (sample 0 without the field, as before
// samples), seeds 7, 8, 9 sent and recorded, one cache key per sample; a second run asks
// nothing; a run of one sample first leaves its answers under the keys sample 0 reuses.
TEST_F(RunnerTest, SamplesAskEachPairNTimesWithSeedsAndCacheKeysPerSample) {
  fs::path one = tmp.path() / "one";
  ASSERT_EQ(test::rar_eval(args(one, "--method zero-shot --seed 7")).exit_code, 0);
  const int after_one = server.request_count();
  EXPECT_EQ(after_one, 4);
  fs::path out = tmp.path() / "three";
  auto r = test::rar_eval(args(out, "--method zero-shot --seed 7 --samples 3"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  // Sample 0 of each item was in the cache under its old key: only samples 1 and 2 asked.
  EXPECT_EQ(server.request_count(), after_one + 8);
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 12u);
  std::map<std::string, std::set<int>> samples_of;
  std::set<std::string> hashes;
  std::set<std::string> answers;
  for (const json& l : lines) {
    const int sample = l.value("sample", 0);
    EXPECT_EQ(l.contains("sample"), sample > 0) << l.dump();
    samples_of[l["item"].get<std::string>()].insert(sample);
    EXPECT_EQ(l["params"]["seed"], 7 + sample) << l.dump();
    hashes.insert(l["request_hash"].get<std::string>());
    answers.insert(l["item"].get<std::string>() + l["raw_text"].get<std::string>());
    EXPECT_EQ(l["status"], "ok") << l.dump();
  }
  for (const auto& [item, s] : samples_of) EXPECT_EQ(s, (std::set<int>{0, 1, 2})) << item;
  EXPECT_EQ(samples_of.size(), 4u);
  EXPECT_EQ(hashes.size(), 12u);
  EXPECT_GT(answers.size(), 4u) << "every seed gave the same answer: the samples do not vary";
  // The seeds the server received.
  std::set<long> seeds;
  for (const test::SeenRequest& s : server.requests())
    if (s.body.contains("seed")) seeds.insert(s.body["seed"].get<long>());
  EXPECT_EQ(seeds, (std::set<long>{7, 8, 9}));
  const std::string tables = read_file(out / "tables.md");
  EXPECT_NE(tables.find("## Repeated samples"), std::string::npos) << tables;
  EXPECT_NE(tables.find("| zero-shot+maj |"), std::string::npos) << tables;
  EXPECT_NE(tables.find("| zero-shot+best |"), std::string::npos) << tables;
  EXPECT_EQ(read_file(one / "tables.md").find("Repeated samples"), std::string::npos);

  // Again into a new directory: every sample from the cache.
  const int before = server.request_count();
  fs::path again = tmp.path() / "again";
  ASSERT_EQ(test::rar_eval(args(again, "--method zero-shot --seed 7 --samples 3")).exit_code, 0);
  EXPECT_EQ(server.request_count(), before);
  EXPECT_EQ(read_file(again / "tables.md"), read_file(out / "tables.md"));
  // Resuming with more samples asks only the new ones.
  ASSERT_EQ(test::rar_eval(args(out, "--method zero-shot --seed 7 --samples 4")).exit_code, 0);
  EXPECT_EQ(server.request_count(), before + 4);
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 16u);
}

// kill -9 in the middle of a run of three samples, then the same command: the tables of an
// uninterrupted run (the done-set is keyed by config, item and sample).
TEST_F(RunnerTest, SamplesKillNineThenResumeGivesIdenticalTables) {
  const std::string methods =
      "--method zero-shot,oracle --concurrency 2 --no-cache --seed 3 --samples 3";
  fs::path whole = tmp.path() / "whole";
  ASSERT_EQ(test::rar_eval(args(whole, methods)).exit_code, 0);
  ASSERT_EQ(item_lines(whole / "results.jsonl").size(), 24u);

  server.set_delay(1.0);  // 20 answers are left after the 4th line: at least 10 s
  fs::path killed = tmp.path() / "killed";
  pid_t pid = spawn(args(killed, methods), tmp.path() / "killed.log");
  wait_for_lines(killed / "results.jsonl", 4);
  ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  const std::size_t partial = item_lines(killed / "results.jsonl").size();
  EXPECT_LT(partial, 24u) << "the run finished before it was killed; nothing was tested";

  server.set_delay(0);
  auto resumed = test::rar_eval(args(killed, methods));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_NE(resumed.out.find("(config, item, sample) pairs already finished"), std::string::npos)
      << resumed.out;
  // Only what was not written was asked again (the resumed run's own count: the server's
  // may still take in a request the killed run had connected for).
  EXPECT_NE(resumed.out.find("billed now: " + std::to_string(24u - partial) + " answers"),
            std::string::npos)
      << resumed.out;
  EXPECT_EQ(item_lines(killed / "results.jsonl").size(), 24u);
  EXPECT_EQ(read_file(killed / "tables.md"), read_file(whole / "tables.md"));
  EXPECT_EQ(read_file(killed / "summary.json"), read_file(whole / "summary.json"));
}

TEST_F(RunnerTest, SigtermStopsCleanlyAndResumes) {
  server.set_delay(1.0);  // 6 s of answers are left when the 2nd line is written
  fs::path out = tmp.path() / "term";
  const std::string methods = "--method zero-shot,oracle --concurrency 1 --no-cache";
  pid_t pid = spawn(args(out, methods), tmp.path() / "term.log");
  wait_for_lines(out / "results.jsonl", 2);
  ::kill(pid, SIGTERM);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 1);
  EXPECT_NE(read_file(tmp.path() / "term.log").find("interrupted"), std::string::npos);
  std::size_t kept = item_lines(out / "results.jsonl").size();  // every line parses
  EXPECT_GE(kept, 2u);
  EXPECT_LT(kept, 8u);
  server.set_delay(0);
  ASSERT_EQ(test::rar_eval(args(out, methods)).exit_code, 0);
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 8u);
  // Each invocation recorded its end: the stopped one as interrupted, the resume as not;
  // the run's wall time is the sum of the two segments.
  ResultsFile res = read_results(out / "results.jsonl");
  ASSERT_EQ(res.runs.size(), 2u);
  ASSERT_EQ(res.run_ends.size(), 2u);
  EXPECT_EQ(res.timed_runs(), 2u);
  EXPECT_TRUE(res.run_ends[0].interrupted);
  EXPECT_FALSE(res.run_ends[1].interrupted);
  EXPECT_EQ(res.run_ends[0].started_at, res.runs[0].started_at);
  EXPECT_GE(*res.run_ends[0].wall_s, 1.0) << "at least one delayed answer";
  EXPECT_DOUBLE_EQ(res.wall_s(), *res.run_ends[0].wall_s + *res.run_ends[1].wall_s);
  EXPECT_FALSE(res.run_ends[1].finished_at.empty());
}

// One writer per --out: a second run into the same dir while the first is running is
// refused at once, naming the first one's pid, and asks nothing; the .lock file the first
// leaves behind locks nothing once it has ended (the kernel drops a flock with its holder).
TEST_F(RunnerTest, ASecondRunIntoTheSameOutIsRefusedNamingTheFirst) {
  server.set_delay(1.0);  // 4 pairs one at a time: the first run lasts > 4 s
  fs::path out = tmp.path() / "busy";
  const std::string methods = "--method zero-shot --concurrency 1 --no-cache";
  pid_t pid = spawn(args(out, methods), tmp.path() / "first.log");
  wait_for_lines(out / "results.jsonl", 1);  // the first one is inside its run
  auto second = test::rar_eval(args(out, methods));
  // Refused while the first still runs (3 answers of 1 s each are left: no race).
  int status = 0;
  EXPECT_EQ(::waitpid(pid, &status, WNOHANG), 0) << "the first run ended before the second did";
  EXPECT_EQ(second.exit_code, 1) << second.out;
  EXPECT_NE(second.out.find("in use by another rar-eval (pid " + std::to_string(pid)),
            std::string::npos)
      << second.out;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << read_file(tmp.path() / "first.log");
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 4u);  // every pair asked once
  EXPECT_EQ(server.request_count(), 4);
  ASSERT_TRUE(fs::exists(out / ".lock"));
  server.set_delay(0);
  auto third = test::rar_eval(args(out, methods));  // the stale file does not stop it
  EXPECT_EQ(third.exit_code, 0) << third.out;
  EXPECT_EQ(server.request_count(), 4);
}

// merge --out and view --out take the same lock: here this test process holds it.
TEST_F(RunnerTest, MergeAndViewRefuseAnOutDirInUse) {
  fs::path run = tmp.path() / "run";
  ASSERT_EQ(test::rar_eval(args(run, "--method chain")).exit_code, 0);
  const std::string global = "--data '" + data.string() + "' --work '" + work.string() + "' ";
  const std::string pid = "(pid " + std::to_string(::getpid());
  fs::path merged = tmp.path() / "merged", site = tmp.path() / "site";
  {
    DirLock a(merged, "test"), b(site, "test");
    auto m =
        test::rar_eval(global + "merge '" + run.string() + "' --out '" + merged.string() + "'");
    EXPECT_EQ(m.exit_code, 1) << m.out;
    EXPECT_NE(m.out.find(pid), std::string::npos) << m.out;
    EXPECT_FALSE(fs::exists(merged / "results.jsonl"));
    auto v = test::rar_eval(global + "view '" + run.string() + "' --out '" + site.string() +
                            "' --resamples 10");
    EXPECT_EQ(v.exit_code, 1) << v.out;
    EXPECT_NE(v.out.find(pid), std::string::npos) << v.out;
    EXPECT_FALSE(fs::exists(site / "index.html"));
    EXPECT_THROW(DirLock(site, "test"), DirLockBusy);  // also within one process
  }
  auto m = test::rar_eval(global + "merge '" + run.string() + "' --out '" + merged.string() + "'");
  EXPECT_EQ(m.exit_code, 0) << m.out;
}

TEST_F(RunnerTest, ShardsMergeToTheWholeRun) {
  const std::string methods = "--method zero-shot,star --no-cache";
  fs::path whole = tmp.path() / "whole";
  ASSERT_EQ(test::rar_eval(args(whole, methods)).exit_code, 0);
  for (int i = 0; i < 3; ++i) {
    fs::path shard = tmp.path() / ("shard" + std::to_string(i));
    auto r = test::rar_eval(args(shard, methods + " --shard " + std::to_string(i) + "/3"));
    ASSERT_EQ(r.exit_code, 0) << r.out;
  }
  EXPECT_EQ(item_lines(tmp.path() / "shard0" / "results.jsonl").size(), 4u);  // items 0, 3
  auto m = test::rar_eval(
      "--data '" + data.string() + "' merge '" + (tmp.path() / "shard0").string() + "' '" +
      (tmp.path() / "shard1").string() + "' '" + (tmp.path() / "shard2").string() + "' --out '" +
      (tmp.path() / "merged").string() + "'");
  ASSERT_EQ(m.exit_code, 0) << m.out;
  EXPECT_EQ(item_lines(tmp.path() / "merged" / "results.jsonl").size(), 8u);
  EXPECT_EQ(read_file(tmp.path() / "merged" / "tables.md"), read_file(whole / "tables.md"));
  // The shards' run ends are kept: the merged run's wall time is their sum.
  EXPECT_EQ(read_results(tmp.path() / "merged").run_ends.size(), 3u);
}

TEST_F(RunnerTest, ConfigFileWithFlagsOverriding) {
  fs::path cfg = tmp.path() / "run.toml";
  std::ofstream(cfg) << "method = \"full-manual\"\nmax-retries = 2\nno-cache = true\n"
                        "[prices.\"fake-vlm\"]\ninput_per_mtok = 2.5\noutput_per_mtok = 10.0\n";
  fs::path out = tmp.path() / "cfg";
  auto r = test::rar_eval(args(out, "--config '" + cfg.string() + "' --method zero-shot"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  ResultsFile res = read_results(out / "results.jsonl");
  ASSERT_EQ(res.runs.size(), 1u);
  const json& c = res.runs[0].config;
  EXPECT_EQ(c["method"], json::array({"zero-shot"}));  // the flag wins; lists typed
  EXPECT_EQ(c["max-retries"], 2);                      // from the file
  EXPECT_EQ(c["no-cache"], true);
  EXPECT_EQ(c["prices"]["fake-vlm"]["input_per_mtok"], 2.5);
  for (const auto& [k, l] : res.lines) {
    EXPECT_EQ(l.method, "zero-shot");
    ASSERT_TRUE(l.answer && l.answer->cost_usd);
    EXPECT_GT(*l.answer->cost_usd, 0);
  }
  std::ofstream(cfg) << "metod = \"zero-shot\"\n";
  auto bad = test::rar_eval(args(tmp.path() / "bad", "--config '" + cfg.string() + "'"));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.out.find("metod"), std::string::npos) << bad.out;
}

TEST_F(RunnerTest, OtherSettingsDoNotResumeIntoTheSameResults) {
  fs::path out = tmp.path() / "fp";
  ASSERT_EQ(test::rar_eval(args(out, "--method zero-shot --no-cache")).exit_code, 0);
  auto r = test::rar_eval(args(out, "--method zero-shot --no-cache --image-quality 50"));
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("choose another --out"), std::string::npos) << r.out;
}

TEST(RunnerOffline, NoEndpointRunsThePredictorsAndSaysHowToGetOne) {
  test::FixtureDataset fixture;
  test::TempDir tmp;
  const std::string global =
      "--data '" + fixture.root().string() + "' --work '" + (tmp.path() / "work").string() + "' ";
  auto r = test::rar_eval(global + "run --items Chair/tiny,Table/mini --out '" +
                          (tmp.path() / "o").string() + "' --progress plain");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("need one: --base-url"), std::string::npos) << r.out;
  std::vector<json> lines = item_lines(tmp.path() / "o" / "results.jsonl");
  EXPECT_EQ(lines.size(), 2 * predictor_names().size());
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "ok");
    EXPECT_FALSE(l.contains("model"));
  }
  auto vlm =
      test::rar_eval(global + "run --method zero-shot --out '" + (tmp.path() / "v").string() + "'");
  EXPECT_EQ(vlm.exit_code, 2);
}

// A run that reaches the file size limit (ulimit -f) stops like one on a full disk: the
// write fails with EFBIG (SIGXFSZ is ignored), the run ends with the reason and exit 1,
// every line written before is kept, and a run without the limit resumes to the end.
TEST(RunnerOffline, AFileSizeLimitStopsTheRunWithTheReason) {
  test::FixtureDataset fixture;
  test::TempDir tmp;
  const std::string run = "--data '" + fixture.root().string() + "' --work '" +
                          (tmp.path() / "work").string() + "' run --items " +
                          test::FixtureDataset::ids() +
                          " --method chain,star,complete --progress plain --out ";
  // The sizes of a whole run: its run line, then 18 item lines.
  const fs::path whole = tmp.path() / "whole";
  ASSERT_EQ(test::rar_eval(run + "'" + whole.string() + "'").exit_code, 0);
  const std::string text = read_file(whole / "results.jsonl");
  const std::size_t run_line = text.find('\n') + 1;
  // bash's ulimit -f counts 1024-byte blocks: the run line fits, not all the items do.
  const std::size_t blocks = (run_line + (text.size() - run_line) / 2) / 1024;
  ASSERT_GT(blocks * 1024, run_line);
  ASSERT_LT(blocks * 1024 + 1024, text.size());
  const fs::path out = tmp.path() / "limited";
  auto r = test::run_command("bash -c 'ulimit -f " + std::to_string(blocks) + " && exec \"$0\" " +
                             "\"$@\"' '" + RAR_EVAL_BIN + "' " + run + "'" + out.string() + "'");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("File too large (the file size limit, ulimit -f)"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("run the same command to resume"), std::string::npos) << r.out;
  // Whole lines only: the last write was cut at the limit, and the torn rest is skipped.
  const std::size_t kept = read_results(out / "results.jsonl").lines.size();
  EXPECT_GT(kept, 0u);
  EXPECT_LT(kept, 18u);
  auto resumed = test::rar_eval(run + "'" + out.string() + "'");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_EQ(read_file(out / "tables.md"), read_file(whole / "tables.md"));
}

// The fixture the suites above run on: complete items in the official layout, manuals
// that poppler renders page by page with their text, the same bytes on every run.
TEST(FixtureDataset, CompleteRenderableAndDeterministic) {
  test::FixtureDataset a, b;
  ASSERT_NE(a.root(), b.root());
  Dataset ds = a.load();
  ASSERT_EQ(ds.items().size(), 6u);
  std::map<std::string, int> categories;
  for (const Item& item : ds.items()) {
    ++categories[item.category];
    EXPECT_TRUE(item.assets.complete()) << item.id();
    ASSERT_EQ(item.assets.manuals.size(), 1u) << item.id();
    EXPECT_EQ(pdf_page_count(item.assets.manuals[0]), 2) << item.id();
  }
  EXPECT_EQ(categories, (std::map<std::string, int>{{"Chair", 3}, {"Table", 3}}));
  EXPECT_EQ(test::FixtureDataset::ids(),
            "Chair/tiny,Chair/small,Chair/stool,Table/mini,Table/low,Table/side");

  test::TempDir work;
  const Item& item = *ds.find("Table/low");
  EXPECT_EQ(item.parts_ct, 5);
  ManualPages pages = render_manual_pages(item, work.path(), {});
  ASSERT_TRUE(pages.ok()) << (pages.errors.empty() ? "" : pages.errors.front());
  ASSERT_EQ(pages.pages.size(), 2u);
  EXPECT_NE(pages.pages[0].text.find("Table low"), std::string::npos) << pages.pages[0].text;
  EXPECT_NE(pages.pages[1].text.find("Step 1"), std::string::npos) << pages.pages[1].text;
  for (const ManualPage& p : pages.pages) EXPECT_GT(p.width, 0);

  // Boxes touch exactly where the truth connects two parts: mesh contact finds the truth.
  const auto geometric = make_geometric_predictor();
  for (const Item& i : ds.items()) EXPECT_EQ(geometric->predict(i, ds), i.connections) << i.id();

  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(a.root())) {
    if (!e.is_regular_file()) continue;
    ++files;
    const fs::path twin = b.root() / fs::relative(e.path(), a.root());
    EXPECT_EQ(read_file(e.path()), read_file(twin)) << twin;
  }
  EXPECT_EQ(files, 1 + 22 + 6);  // main_data.json, a mesh per part, a manual per item
}

TEST(RunnerUnits, ConfigsShardsAndTornLines) {
  auto configs = expand_run_configs({"all", "chain"}, {1, 3},
                                    {RetrievalScope::kWithin, RetrievalScope::kCross});
  std::vector<std::string> ids;
  for (const auto& c : configs) ids.push_back(c.id());
  // "all" is every method of the registry in its order, k then scope multiplying those that
  // take them: the paper's in this order, with any later method between or after them.
  const std::vector<std::string> paper{"zero-shot",
                                       "cover-page",
                                       "rag-images/k=1/within",
                                       "rag-images/k=1/cross",
                                       "rag-images/k=3/within",
                                       "rag-images/k=3/cross",
                                       "full-manual",
                                       "oracle",
                                       "chain"};
  std::vector<std::string> papers;
  for (const std::string& id : ids)
    if (std::find(paper.begin(), paper.end(), id) != paper.end()) papers.push_back(id);
  EXPECT_EQ(papers, paper);
  std::size_t expected = 1;  // chain
  for (const MethodSpec& m : method_registry())
    expected += (m.takes_k ? 2 : 1) * (m.takes_scope ? 2 : 1);
  EXPECT_EQ(ids.size(), expected);
  EXPECT_EQ(ids.back(), "chain");
  EXPECT_THROW(expand_run_configs({"few-shot"}, {3}, {}), std::invalid_argument);
  EXPECT_EQ(parse_shard("2/5"), std::make_pair(2, 5));
  for (const char* bad : {"5/5", "-1/2", "1", "a/b", "1/0", "1/2x"})
    EXPECT_THROW(parse_shard(bad), std::invalid_argument) << bad;

  std::vector<Item> items(7);
  std::vector<const Item*> ptrs;
  for (auto& i : items) ptrs.push_back(&i);
  std::set<const Item*> seen;
  for (int s = 0; s < 3; ++s)
    for (const Item* i : shard_items(ptrs, s, 3)) EXPECT_TRUE(seen.insert(i).second);
  EXPECT_EQ(seen.size(), 7u);

  test::TempDir tmp;
  fs::path f = tmp.path() / "results.jsonl";
  std::ofstream(f) << R"({"type":"item","config":"c","item":"A/x","status":"ok","edges":[]})"
                      "\n"
                   << R"({"type":"item","config":"c","item":"A/x","status":"api_error"})"
                      "\n"
                   << R"({"type":"item","config":"c","item":"A/y","sta)";
  ResultsFile r = read_results(f);
  ASSERT_EQ(r.lines.size(), 1u);
  EXPECT_EQ(r.lines.begin()->second.status, Status::kOk);  // a later failure never replaces it
}

// Every setting that shapes a request is part of the run's fingerprint.
// retrieval_hits and run_end lines read back typed; a hit's null score or distance is
// none, a mistyped one an error naming the field; lines without hits say so.
TEST(RunnerUnits, RetrievalHitsAndRunEndsReadBack) {
  test::TempDir tmp;
  fs::path f = tmp.path() / "results.jsonl";
  std::ofstream(f)
      << R"({"type":"run","started_at":"2030-01-01T00:00:00Z"})"
         "\n"
      << R"({"type":"item","config":"c","item":"A/x","status":"ok","edges":[],)"
         R"("retrieval_hits":[{"item":"A/y","score":null,"distance":0.5,"retriever":"clip"},)"
         R"({"item":"A/z","score":3.5,"distance":null,"retriever":"bm25"}]})"
         "\n"
      << R"({"type":"item","config":"c","item":"A/w","status":"ok","edges":[]})"
         "\n"
      << R"({"type":"run_end","wall_s":2.5,"finished_at":"2030-01-01T00:00:03Z"})"
         "\n";
  ResultsFile r = read_results(f);
  const ResultLine* x = r.find("c", "A/x");
  ASSERT_TRUE(x && x->request && x->request->has_retrieval_hits);
  const std::vector<RecordedHit>& hits = x->request->retrieval_hits;
  ASSERT_EQ(hits.size(), 2u);
  EXPECT_FALSE(hits[0].score);
  EXPECT_EQ(hits[0].distance, 0.5);
  EXPECT_EQ(hits[1].score, 3.5);
  EXPECT_FALSE(hits[1].distance);
  EXPECT_FALSE(r.find("c", "A/w")->request);
  EXPECT_EQ(r.timed_runs(), 1u);
  EXPECT_DOUBLE_EQ(r.wall_s(), 2.5);
  std::ofstream(f) << R"({"type":"item","config":"c","item":"A/x","status":"ok","edges":[],)"
                      R"("retrieval_hits":[{"item":"A/y","score":1,"distance":"far"}]})"
                      "\n";
  try {
    read_results(f);
    ADD_FAILURE() << "a mistyped distance was read";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("retrieval_hits[0].distance"), std::string::npos)
        << e.what();
  }
}

TEST(RunnerUnits, EveryRequestSettingChangesTheFingerprint) {
  RunFingerprint base;
  base.model = "m";
  base.max_tokens = 4096;
  base.dpi = 100;
  base.rag_retriever = "clip";
  base.rag_query = "text";
  base.clip_model = "rar-clip/ViT-B-32.pt";
  base.prompts_digest = "abc";
  const std::string h = base.hex();
  EXPECT_EQ(h, RunFingerprint(base).hex());
  std::vector<std::pair<std::string, std::function<void(RunFingerprint&)>>> changes = {
      {"model", [](RunFingerprint& f) { f.model = "n"; }},
      {"temperature", [](RunFingerprint& f) { f.temperature = 0.5; }},
      {"top_p", [](RunFingerprint& f) { f.top_p = 0.9; }},
      {"max_tokens", [](RunFingerprint& f) { f.max_tokens = 1024; }},
      {"seed", [](RunFingerprint& f) { f.seed = 7; }},
      {"json_schema", [](RunFingerprint& f) { f.json_schema = false; }},
      {"image format", [](RunFingerprint& f) { f.images.format = "png"; }},
      {"image max side", [](RunFingerprint& f) { f.images.max_side = 512; }},
      {"image quality", [](RunFingerprint& f) { f.images.quality = 50; }},
      {"image detail", [](RunFingerprint& f) { f.images.detail = "low"; }},
      {"dpi", [](RunFingerprint& f) { f.dpi = 150; }},
      {"retriever", [](RunFingerprint& f) { f.rag_retriever = "thumbnail"; }},
      {"query", [](RunFingerprint& f) { f.rag_query = "overview"; }},
      {"clip model", [](RunFingerprint& f) { f.clip_model = "other.pt"; }},
      {"prompts", [](RunFingerprint& f) { f.prompts_digest = "abd"; }},
  };
  for (auto& [name, change] : changes) {
    RunFingerprint f = base;
    change(f);
    EXPECT_NE(f.hex(), h) << name;
  }
  // k and scope are not in it: they are in the config id, so they never mix in one row.
  EXPECT_NE(MethodConfig({"rag-images", 1, RetrievalScope::kWithin}).id(),
            MethodConfig({"rag-images", 3, RetrievalScope::kWithin}).id());
}

TEST(RunnerUnits, Quantiles) {
  EXPECT_EQ(quantile({}, 0.5), 0);
  EXPECT_DOUBLE_EQ(quantile({3, 1, 2}, 0.5), 2);
  EXPECT_DOUBLE_EQ(quantile({1, 2, 3, 4}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(quantile({1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}, 0.95), 10.5);
}

}  // namespace
}  // namespace rar
