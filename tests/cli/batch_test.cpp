// run --batch against the fake server's Batch API, over real HTTP, with the binary: the
// batch run's tables equal the direct run's; every body it sends (each line's chat body,
// the batch create request, the upload's fields) is valid against OpenAI's OpenAPI
// document; killed (SIGKILL) after upload, after create and while polling, a restarted run
// submits no request twice; an expired half-done batch is followed by one of the other half
// only; failed batches and error lines become api_error lines; SIGINT leaves the batches
// running and --batch-cancel cancels them; --batch-export / --batch-import run offline;
// batch prices apply.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <thread>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "openapi_check.hpp"
#include "support.hpp"

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using rar::test::shell_quoted;

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::vector<json> item_lines(const fs::path& results) {
  std::vector<json> out;
  std::ifstream in(results);
  for (std::string line; std::getline(in, line);) {
    json j = json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.value("type", "") == "item") out.push_back(j);
  }
  return out;
}

// Waits for `done` (a state the test drives the server into, never a duration); the bound
// only keeps a broken build from hanging the suite.
bool wait_for(const std::function<bool()>& done) {
  for (int i = 0; i < 60000; ++i) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

// The binary as a child process whose pid the test holds (to kill it at a known step).
struct Child {
  pid_t pid = -1;
  fs::path log;
  int wait() {
    int status = 0;
    waitpid(pid, &status, 0);
    pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
};

Child spawn(const std::string& args, const fs::path& log) {
  const std::string cmd = std::string("exec '") + RAR_EVAL_BIN + "' " + args;
  const std::string log_path = log.string();
  Child c;
  c.log = log;
  c.pid = fork();
  if (c.pid == 0) {
    int fd = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 1);
    dup2(fd, 2);
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return c;
}

class BatchRun : public ::testing::Test {
 protected:
  // Two methods on the six fixture items: 12 requests, 3 batches of at most 5 lines.
  std::string args(const fs::path& out, const std::string& extra,
                   const std::string& methods = "zero-shot,oracle") {
    return "--data " + shell_quoted(fixture.root()) + " --work " +
           shell_quoted(tmp.path() / "work") + " run --method " + methods +
           " --rag-retriever thumbnail --rag-query overview --items " +
           rar::test::FixtureDataset::ids() + " --base-url " + server.base_url() +
           " --model fake-vlm --api-key-env '' --no-cache --progress plain --out " +
           shell_quoted(out) + " " + extra;
  }
  static constexpr const char* kBatch =
      "--batch --batch-poll 0.01 --batch-poll-max 0.05 --batch-max-lines 5";
  // The tables of the same run asked directly (by a server of its own).
  std::string direct_tables(const std::string& methods = "zero-shot,oracle") {
    rar::test::FakeVlmServer direct;
    const fs::path out = tmp.path() / ("direct-" + std::to_string(++directs));
    auto r = rar::test::rar_eval(
        "--data " + shell_quoted(fixture.root()) + " --work " + shell_quoted(tmp.path() / "work") +
        " run --method " + methods + " --rag-retriever thumbnail --rag-query overview --items " +
        rar::test::FixtureDataset::ids() + " --base-url " + direct.base_url() +
        " --model fake-vlm --api-key-env '' --no-cache --progress plain --out " +
        shell_quoted(out));
    EXPECT_EQ(r.exit_code, 0) << r.out;
    return slurp(out / "tables.md");
  }
  void expect_each_submitted_once(std::size_t requests) {
    auto subs = server.batch_submissions();
    EXPECT_EQ(subs.size(), requests);
    for (const auto& [id, n] : subs) EXPECT_EQ(n, 1) << id << " was submitted " << n << " times";
  }

  rar::test::FixtureDataset fixture;
  rar::test::TempDir tmp;
  rar::test::FakeVlmServer server;
  int directs = 0;
};

TEST_F(BatchRun, TablesEqualTheDirectRunsAndEveryBodyIsValid) {
  RAR_REQUIRE_OPENAPI(doc);
  const fs::path out = tmp.path() / "batch";
  auto r = rar::test::rar_eval(args(out, kBatch, "all"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string batch = slurp(out / "tables.md"), direct = direct_tables("all");
  EXPECT_EQ(batch, direct);
  std::cout << "--- batch run's tables.md:\n" << batch << "--- direct run's tables.md:\n" << direct;
  std::vector<json> lines = item_lines(out / "results.jsonl");
  std::set<std::string> batch_ids, hashes;
  for (const json& l : lines) {
    if (!l.contains("request_hash")) continue;  // skipped before asking
    hashes.insert(l["request_hash"].get<std::string>());
    EXPECT_EQ(l.value("batch", false), true) << l.dump();
    batch_ids.insert(l.value("batch_id", ""));
  }
  const int asked = static_cast<int>(hashes.size());  // the same request is asked once
  ASSERT_GT(asked, 12);
  // Split at 5 lines: every input file holds at most 5, and all of them are batches.
  std::vector<fs::path> inputs;
  for (const auto& e : fs::directory_iterator(out))
    if (e.path().filename().string().rfind("batch-input-", 0) == 0) inputs.push_back(e.path());
  EXPECT_EQ(inputs.size(), static_cast<std::size_t>((asked + 4) / 5));
  EXPECT_EQ(batch_ids.size(), inputs.size());
  EXPECT_EQ(server.batches_created(), static_cast<int>(inputs.size()));
  for (const fs::path& f : inputs) {
    std::ifstream in(f);
    int n = 0;
    for (std::string line; std::getline(in, line);) ++n;
    EXPECT_LE(n, 5) << f;
  }
  expect_each_submitted_once(static_cast<std::size_t>(asked));
  // No batch held a custom_id twice (the fake server fails such a batch).
  for (const json& b : server.batches()) EXPECT_EQ(b["status"], "completed") << b.dump();
  // Every line's body, the batch create requests and the uploads against the document.
  auto v = rar::test::validate_batch_lines(inputs);
  EXPECT_EQ(v.exit_code, 0) << v.out;
  auto c = rar::test::validate_openapi("CreateBatchRequest", server.batch_create_bodies(),
                                       tmp.path() / "bodies", "create");
  EXPECT_EQ(c.exit_code, 0) << c.out;
  auto u = rar::test::validate_openapi("CreateFileRequest", server.upload_fields(),
                                       tmp.path() / "bodies", "upload");
  EXPECT_EQ(u.exit_code, 0) << u.out;
  // The batch line body is the chat body a direct request sends.
  for (const json& body : server.batch_create_bodies()) {
    EXPECT_EQ(body["endpoint"], "/v1/chat/completions");
    EXPECT_EQ(body["completion_window"], "24h");
    EXPECT_EQ(body["metadata"]["rar_eval_run"], "batch");
  }
}

// The fake server's own check, through curl: a batch whose input holds a custom_id twice
// fails validation (what OpenAI does), so the tests above would see one rar-eval sent.
TEST_F(BatchRun, TheFakeServerFailsABatchWithADuplicateCustomId) {
  const fs::path input = tmp.path() / "dup.jsonl";
  const json body{{"model", "fake-vlm"},
                  {"temperature", 0},
                  {"max_tokens", 4096},
                  {"top_p", 1},
                  {"messages", {{{"role", "user"}, {"content", "part_0 part_1"}}}}};
  std::ofstream(input) << json{{"custom_id", "a"},
                               {"method", "POST"},
                               {"url", "/v1/chat/completions"},
                               {"body", body}}
                              .dump()
                       << "\n"
                       << json{{"custom_id", "a"},
                               {"method", "POST"},
                               {"url", "/v1/chat/completions"},
                               {"body", body}}
                              .dump()
                       << "\n";
  auto up = rar::test::run_command("curl -s -F purpose=batch -F 'file=@" + input.string() + "' " +
                                   server.base_url() + "/files");
  ASSERT_EQ(up.exit_code, 0) << up.out;
  const std::string file_id = json::parse(up.out).value("id", "");
  auto create = rar::test::run_command("curl -s -H 'Content-Type: application/json' -d '" +
                                       json{{"input_file_id", file_id},
                                            {"endpoint", "/v1/chat/completions"},
                                            {"completion_window", "24h"}}
                                           .dump() +
                                       "' " + server.base_url() + "/batches");
  ASSERT_EQ(create.exit_code, 0) << create.out;
  const std::string id = json::parse(create.out).value("id", "");
  auto poll = rar::test::run_command("curl -s " + server.base_url() + "/batches/" + id);
  const json batch = json::parse(poll.out);
  EXPECT_EQ(batch["status"], "failed") << poll.out;
  EXPECT_EQ(batch["errors"]["data"][0]["code"], "duplicate_custom_id") << poll.out;
}

TEST_F(BatchRun, TheByteLimitSplitsFilesToo) {
  const fs::path out = tmp.path() / "bytes";
  // A line is some 40 kB (the base64 overview): a few lines per file.
  auto r = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-bytes 100000"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  int files = 0;
  for (const auto& e : fs::directory_iterator(out))
    if (e.path().filename().string().rfind("batch-input-", 0) == 0) {
      ++files;
      EXPECT_LE(fs::file_size(e.path()), 100000u) << e.path();
    }
  EXPECT_GT(files, 1);
  EXPECT_EQ(server.batches_created(), files);
  expect_each_submitted_once(12);
}

// A run killed at each step, then started again.
struct Kill {
  std::string name;
  std::function<void(rar::test::FakeVlmServer&)> arm;  // before the first run
  std::function<bool(rar::test::FakeVlmServer&)> reached;
};

void PrintTo(const Kill& k, std::ostream* os) { *os << k.name; }

class KilledBatchRun : public BatchRun, public ::testing::WithParamInterface<Kill> {};

TEST_P(KilledBatchRun, RestartSubmitsNothingTwiceAndEndsWithTheSameTables) {
  const fs::path out = tmp.path() / "killed";
  GetParam().arm(server);
  Child child = spawn(args(out, kBatch), tmp.path() / "first.log");
  const bool reached = wait_for([&] { return GetParam().reached(server); });
  kill(child.pid, SIGKILL);
  EXPECT_EQ(child.wait(), 128 + SIGKILL);
  ASSERT_TRUE(reached) << slurp(child.log);
  server.release_hold();
  server.set_batch_faults({});  // no more slow states
  auto r = rar::test::rar_eval(args(out, kBatch));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  expect_each_submitted_once(12);
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 12u);
}

INSTANTIATE_TEST_SUITE_P(
    Steps, KilledBatchRun,
    ::testing::Values(
        // The file is uploaded; the batch create request never gets through.
        Kill{"after_upload",
             [](rar::test::FakeVlmServer& s) {
               s.hold_next_post("/v1/batches", rar::test::HoldMode::kBefore);
             },
             [](rar::test::FakeVlmServer& s) { return s.held_count() > 0; }},
        // The batch is created, but its id never reaches the client (nor its journal).
        Kill{"after_create",
             [](rar::test::FakeVlmServer& s) {
               s.hold_next_post("/v1/batches", rar::test::HoldMode::kAfter);
             },
             [](rar::test::FakeVlmServer& s) { return s.held_count() > 0; }},
        // Every batch created and in progress, polled a few times.
        Kill{"while_polling",
             [](rar::test::FakeVlmServer& s) { s.set_batch_faults({.polls_per_state = 1000000}); },
             [](rar::test::FakeVlmServer& s) {
               return s.batches_created() == 3 && s.batch_polls() >= 6;
             }}),
    [](const auto& info) { return info.param.name; });

TEST_F(BatchRun, AnExpiredHalfDoneBatchIsFollowedByOneOfTheOtherHalfOnly) {
  server.set_batch_faults({.expire_half = true});
  const fs::path out = tmp.path() / "expired";
  auto r = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-lines 100"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  std::vector<json> batches = server.batches();
  ASSERT_EQ(batches.size(), 2u) << r.out;
  EXPECT_EQ(batches[0]["status"], "expired");
  EXPECT_EQ(batches[1]["status"], "completed");
  std::vector<std::string> first = server.batch_lines(batches[0]["id"]);
  std::vector<std::string> second = server.batch_lines(batches[1]["id"]);
  ASSERT_EQ(first.size(), 12u);
  // The fake answers the first half of the lines as sent; the second batch asks the rest.
  EXPECT_EQ(std::vector<std::string>(first.begin() + 6, first.end()), second);
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
}

TEST_F(BatchRun, ACompletedBatchWithNoOutputFileIsSubmittedAgain) {
  server.set_batch_faults({.no_output_file = true});
  const fs::path out = tmp.path() / "no-output";
  auto r = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-lines 100"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("completed with no output_file_id"), std::string::npos) << r.out;
  ASSERT_EQ(server.batches_created(), 2);
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
}

TEST_F(BatchRun, AFailedBatchIsAnApiErrorWithItsCodeAndARerunAsksAgain) {
  server.set_batch_faults({.fail_code = "token_limit_exceeded"});
  const fs::path out = tmp.path() / "failed";
  auto r = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-lines 100"));
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_EQ(server.batches_created(), 1);
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 12u);
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "api_error");
    EXPECT_NE(l["reason"].get<std::string>().find("failed: token_limit_exceeded"),
              std::string::npos)
        << l["reason"];
    EXPECT_EQ(l["batch_id"], "batch_1");
  }
  auto again = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-lines 100"));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(server.batches_created(), 2);
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
}

TEST_F(BatchRun, ErrorLinesAreApiErrorsAndCutAnswersTruncated) {
  // Lines are answered in file order: the first two by these faults.
  server.script({{rar::test::FakeReply::kStatus400}, {rar::test::FakeReply::kLength}});
  const fs::path out = tmp.path() / "errors";
  auto r = rar::test::rar_eval(args(out, "--batch --batch-poll 0.01 --batch-max-lines 100"));
  EXPECT_EQ(r.exit_code, 1) << r.out;  // an api_error pair is not final
  std::map<std::string, int> statuses;
  for (const json& l : item_lines(out / "results.jsonl")) {
    ++statuses[l["status"]];
    if (l["status"] == "api_error") {
      EXPECT_NE(l["reason"].get<std::string>().find("HTTP 400: Invalid image"), std::string::npos)
          << l["reason"];
      EXPECT_EQ(l["http_status"], 400);
    }
  }
  EXPECT_EQ(statuses["api_error"], 1) << r.out;
  EXPECT_EQ(statuses["truncated"], 1) << r.out;
  EXPECT_EQ(statuses["ok"], 10) << r.out;
}

TEST_F(BatchRun, SigintLeavesBatchesRunningAndBatchCancelCancelsThem) {
  server.set_batch_faults({.polls_per_state = 1000000});
  const fs::path out = tmp.path() / "sigint";
  Child child = spawn(args(out, kBatch), tmp.path() / "sigint.log");
  ASSERT_TRUE(wait_for([&] { return server.batches_created() == 3 && server.batch_polls() >= 3; }));
  kill(child.pid, SIGINT);
  EXPECT_EQ(child.wait(), 1);
  const std::string log = slurp(child.log);
  EXPECT_NE(log.find("3 batches keep running"), std::string::npos) << log;
  EXPECT_NE(log.find("--batch-cancel"), std::string::npos) << log;
  for (const json& b : server.batches()) EXPECT_EQ(b["status"], "validating") << b.dump();
  auto c = rar::test::rar_eval(args(out, "--batch-cancel"));
  EXPECT_EQ(c.exit_code, 0) << c.out;
  EXPECT_NE(c.out.find("cancelled 3 batches"), std::string::npos) << c.out;
  for (const json& b : server.batches()) EXPECT_EQ(b["status"], "cancelled") << b.dump();
  EXPECT_TRUE(item_lines(out / "results.jsonl").empty());
  // A later --batch run submits the cancelled requests again, once each.
  server.set_batch_faults({});
  auto r = rar::test::rar_eval(args(out, kBatch));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(server.batches_created(), 6);
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
}

TEST_F(BatchRun, ExportThenImportRunsWithNoEndpoint) {
  RAR_REQUIRE_OPENAPI(doc);
  const fs::path out = tmp.path() / "offline", file = tmp.path() / "requests.jsonl";
  const std::string offline =
      "--data " + shell_quoted(fixture.root()) + " --work " + shell_quoted(tmp.path() / "work") +
      " run --method zero-shot,oracle --items " + rar::test::FixtureDataset::ids() +
      " --model fake-vlm --api-key-env '' --no-cache --progress plain --out " + shell_quoted(out);
  auto e = rar::test::rar_eval(offline + " --batch-export " + shell_quoted(file));
  ASSERT_EQ(e.exit_code, 0) << e.out;
  EXPECT_NE(e.out.find("wrote 12 requests"), std::string::npos) << e.out;
  EXPECT_EQ(server.request_count(), 0);
  auto v = rar::test::validate_batch_lines({file});
  EXPECT_EQ(v.exit_code, 0) << v.out;
  // Answer it as vLLM's run-batch would: one output line per request, in another order.
  std::vector<std::string> answers;
  std::ifstream in(file);
  for (std::string text; std::getline(in, text);) {
    json line = json::parse(text);
    // The text and the usage the fake server would answer with.
    std::string user;
    long images = 0;
    for (const json& m : line["body"]["messages"]) {
      if (m["role"] != "user") continue;
      if (m["content"].is_string()) {
        user += m["content"].get<std::string>();
        continue;
      }
      for (const json& p : m["content"]) {
        if (p["type"] == "text") user += p["text"].get<std::string>() + "\n";
        images += p["type"] == "image_url" ? 1 : 0;
      }
    }
    const std::string text_out = rar::test::FakeVlmServer::default_answer(user);
    json body{{"id", "cmpl-1"},
              {"object", "chat.completion"},
              {"model", "fake-vlm"},
              {"choices",
               {{{"index", 0},
                 {"message", {{"role", "assistant"}, {"content", text_out}}},
                 {"finish_reason", "stop"}}}},
              {"usage",
               {{"prompt_tokens", static_cast<long>(user.size() / 4) + 85 * images},
                {"completion_tokens", static_cast<long>(text_out.size() / 4 + 1)},
                {"total_tokens", 0}}}};
    answers.push_back(json{
        {"id", "vllm-1"},
        {"custom_id", line["custom_id"]},
        {"response", {{"status_code", 200}, {"request_id", "r"}, {"body", body}}},
        {"error",
         nullptr}}.dump());
  }
  ASSERT_EQ(answers.size(), 12u);
  std::ofstream output(tmp.path() / "output.jsonl");
  for (auto it = answers.rbegin(); it != answers.rend(); ++it) output << *it << "\n";
  output.close();
  auto i =
      rar::test::rar_eval(offline + " --batch-import " + shell_quoted(tmp.path() / "output.jsonl"));
  ASSERT_EQ(i.exit_code, 0) << i.out;
  EXPECT_EQ(server.request_count(), 0);
  for (const json& l : item_lines(out / "results.jsonl")) {
    EXPECT_EQ(l["status"], "ok") << l.dump();
    EXPECT_EQ(l["batch_id"], "import:output.jsonl");
  }
  EXPECT_EQ(slurp(out / "tables.md"), direct_tables());
}

TEST_F(BatchRun, BatchAnswersArePricedAtBatchPricesElseAtListWithAWarning) {
  const fs::path config = tmp.path() / "prices.toml";
  std::ofstream(config) << "[prices.\"fake-vlm\"]\ninput_per_mtok = 2.5\noutput_per_mtok = 10\n"
                           "batch_input_per_mtok = 1.25\nbatch_output_per_mtok = 5\n";
  const fs::path list = tmp.path() / "list.toml";
  std::ofstream(list) << "[prices.\"fake-vlm\"]\ninput_per_mtok = 2.5\noutput_per_mtok = 10\n";
  for (const auto& [file, in_rate, out_rate] :
       {std::tuple{config, 1.25, 5.0}, std::tuple{list, 2.5, 10.0}}) {
    const fs::path out = tmp.path() / file.stem();
    auto r =
        rar::test::rar_eval(args(out, std::string(kBatch) + " --config " + shell_quoted(file)));
    ASSERT_EQ(r.exit_code, 0) << r.out;
    EXPECT_EQ(r.out.find("priced at list") != std::string::npos, file == list) << r.out;
    for (const json& l : item_lines(out / "results.jsonl")) {
      const double want = (l["usage"]["prompt_tokens"].get<double>() * in_rate +
                           l["usage"]["completion_tokens"].get<double>() * out_rate) /
                          1e6;
      EXPECT_NEAR(l["cost_usd"].get<double>(), want, 1e-12) << l.dump();
    }
  }
}

TEST_F(BatchRun, AzureBatchesUseItsPathsAndLineUrl) {
  rar::test::FakeExpectations azure;
  azure.azure = true;
  server.set_expectations(azure);
  const fs::path out = tmp.path() / "azure";
  std::string azure_args =
      args(out, std::string(kBatch) + " --azure --azure-api-version 2024-10-21");
  // Azure's base URL is the resource's root, without /v1.
  azure_args.replace(azure_args.find(server.base_url()), server.base_url().size(),
                     server.root_url());
  auto r = rar::test::rar_eval(azure_args);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  for (const json& body : server.batch_create_bodies())
    EXPECT_EQ(body["endpoint"], "/chat/completions");
  for (const json& l : item_lines(out / "results.jsonl")) EXPECT_EQ(l["status"], "ok") << l.dump();
  expect_each_submitted_once(12);
}

}  // namespace
