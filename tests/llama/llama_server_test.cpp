// rar-eval run against a REAL OpenAI-compatible multimodal server: llama.cpp's
// llama-server (tools/build-llama-server.sh) serving a tiny random-weight vision model
// written at test time (make_tiny_vlm.py), on 127.0.0.1 with an ephemeral port. Each test
// starts its own server through llama-server-ctl.sh and stops it at the end.
//
// A random model's answers are meaningless; what these tests check is the run semantics a
// real server exposes: every method's request is accepted, cut answers are not final,
// settings cannot be mixed in one results file, failures are fast and loud, the served
// model, latency, tokens and cost are recorded on one basis, and kills and restarts of
// either side resume to the tables of an uninterrupted run.
//
// Timing: the suite runs beside builds on two cores (ctest -j2). No wall-clock figure
// decides a test unless time is what it tests, and then with a margin of 10x or more. A dead
// endpoint is a test::DeadPort (bound, never listened on, held for the test's life); a
// server that must come back on its port after a SIGKILL gets a port no other test can take
// meanwhile (fixed_port_server), and the run waiting for it retries for 20 s or more.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <regex>
#include <set>
#include <thread>

#include "openapi_check.hpp"
#include "rar/methods.hpp"
#include "rar/results.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

const char* kItems = "Bench/applaro,Chair/skogsta,Chair/ivar,Chair/kyrre";

std::string quote(const fs::path& p) { return "'" + p.string() + "'"; }

std::vector<json> item_lines(const fs::path& results) {
  std::vector<json> out;
  std::ifstream in(results);
  std::string line;
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, false);
    if (j.is_object() && j.value("type", "") == "item") out.push_back(j);
  }
  return out;
}

// The line that counts per (config, item): the last one (what the runner's reader keeps
// when no final line is followed by a non-final one, which these tests do not write).
std::map<std::string, json> last_lines(const fs::path& results) {
  std::map<std::string, json> out;
  for (json& l : item_lines(results))
    out[l["config"].get<std::string>() + "\t" + l["item"].get<std::string>()] = l;
  return out;
}

std::map<std::string, int> statuses(const std::map<std::string, json>& lines) {
  std::map<std::string, int> out;
  for (const auto& [k, l] : lines) ++out[l["status"].get<std::string>()];
  return out;
}

// One llama-server, started in the constructor and stopped in the destructor.
class LlamaServer {
 public:
  LlamaServer(const fs::path& state, const std::string& extra_args = "") : state_(state) {
    auto r = ctl("start", extra_args);
    start_output_ = r.out;
    if (r.exit_code == 0 && fs::exists(state_ / "url")) url_ = trim(read_file(state_ / "url"));
  }
  ~LlamaServer() { ctl("stop"); }
  LlamaServer(const LlamaServer&) = delete;
  LlamaServer& operator=(const LlamaServer&) = delete;

  bool running() const { return !url_.empty(); }
  const std::string& url() const { return url_; }
  const std::string& start_output() const { return start_output_; }
  std::string log() const { return read_file(state_ / "server.log"); }
  // A port on which nothing listens any more: this server's, after it was stopped.
  void stop() { ctl("stop"); }
  void kill9() {
    pid_t pid = std::stoi(read_file(state_ / "pid"));
    ::kill(pid, SIGKILL);
    for (int i = 0; i < 100 && ::kill(pid, 0) == 0; ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  bool restart() { return ctl("restart").exit_code == 0; }

 private:
  static std::string trim(std::string s) {
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
  }
  test::CommandResult ctl(const std::string& action, const std::string& extra = "") const {
    return test::run_command("bash '" + std::string(RAR_SOURCE_DIR) +
                             "/tests/llama/llama-server-ctl.sh' " + action + " " + quote(state_) +
                             " " + extra);
  }
  fs::path state_;
  std::string url_;
  std::string start_output_;
};

// Skips when llama-server was not built here; in CI (CI=true) that is a failure.
#define RAR_REQUIRE_LLAMA_SERVER(server)                                         \
  if (!(server).running()) {                                                     \
    if (::rar::test::in_ci() ||                                                  \
        (server).start_output().find("no llama-server at") == std::string::npos) \
      FAIL() << "llama-server did not start:\n" << (server).start_output();      \
    GTEST_SKIP() << "llama-server not built (tools/build-llama-server.sh):\n"    \
                 << (server).start_output();                                     \
  }

// Ports below the kernel's ephemeral range (/proc/sys/net/ipv4/ip_local_port_range), in a
// random order: the kernel never gives them to bind(port 0) or to a client's connection, so
// while a server on one is down (killed, about to restart) no server or client of another
// test can take it; only an explicit bind could, and every other server here binds port 0.
std::vector<int> ports_below_the_ephemeral_range() {
  int low = 32768, high = 60999;
  std::ifstream("/proc/sys/net/ipv4/ip_local_port_range") >> low >> high;
  std::vector<int> ports;
  for (int p = std::max(1024, low - 8000); p < low; ++p) ports.push_back(p);
  std::mt19937 gen(static_cast<unsigned>(::getpid()) ^
                   static_cast<unsigned>(Clock::now().time_since_epoch().count()));
  std::shuffle(ports.begin(), ports.end(), gen);
  return ports;
}

// A server on such a port (the first of up to 20 that llama-server could bind; a port some
// other process holds is skipped), so that `restart` after kill9() finds its port free.
std::unique_ptr<LlamaServer> fixed_port_server(const fs::path& state) {
  std::unique_ptr<LlamaServer> server;
  std::vector<int> ports = ports_below_the_ephemeral_range();
  for (std::size_t i = 0; i < std::min<std::size_t>(20, ports.size()); ++i) {
    server.reset();
    server = std::make_unique<LlamaServer>(state, "--port " + std::to_string(ports[i]));
    if (server->running() || server->start_output().find("is in use") == std::string::npos) break;
  }
  if (!server) server = std::make_unique<LlamaServer>(state);  // no such port: port 0
  return server;
}

class LlamaRun : public ::testing::Test {
 protected:
  void SetUp() override {
    RAR_REQUIRE_REAL_DATA(dir);
    data = dir;
    ::unsetenv("RAR_CLIP_MODEL");
  }
  // A run's command line against `url`: `extra` adds flags, and replaces the defaults
  // below that it names.
  std::string args(const std::string& url, const fs::path& out, const std::string& extra,
                   const std::string& items = kItems) const {
    const std::vector<std::pair<std::string, std::string>> defaults = {
        {"--model", "tiny-vlm"},          {"--api-key-env", "RAR_LLAMA_TEST_NO_KEY"},
        {"--rag-retriever", "thumbnail"}, {"--rag-query", "overview"},
        {"--progress", "plain"},          {"--backoff-initial", "0.05"},
        {"--backoff-max", "0.2"},         {"--image-max-side", "256"},
        {"--max-tokens", "200"},          {"--cache", quote(tmp.path() / "cache.sqlite")}};
    std::string line = "--data " + quote(data) + " --work " + quote(RAR_TEST_WORK_DIR) +
                       " run --items " + items + " --base-url " + url + " --out " + quote(out);
    const std::string padded = " " + extra + " ";
    for (const auto& [flag, value] : defaults)
      if (padded.find(" " + flag + " ") == std::string::npos) line += " " + flag + " " + value;
    return line + " " + extra;
  }
  test::CommandResult run(const std::string& url, const fs::path& out, const std::string& extra,
                          const std::string& items = kItems) const {
    return test::rar_eval(args(url, out, extra, items));
  }

  fs::path data;
  test::TempDir tmp;
};

// Every method is accepted by a real server, with and without the JSON schema, and the
// model that answered is the one recorded and named in the tables (defect 5).
TEST_F(LlamaRun, EveryMethodWithAndWithoutTheSchema) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "schema";
  auto r = run(server.url(), out,
               "--method all --k 1 --retrieval within,cross --model "
               "gpt-4o-does-not-exist");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  auto lines = last_lines(out / "results.jsonl");
  std::size_t configs = 0;  // every method of the registry, twice where it takes a scope
  for (const rar::MethodSpec& m : rar::method_registry()) configs += m.takes_scope ? 2 : 1;
  ASSERT_EQ(lines.size(), configs * 4u) << r.out;
  std::set<std::string> served;
  for (const auto& [k, l] : lines) {
    EXPECT_TRUE(l["status"] == "ok" || l["status"] == "truncated") << l.dump();
    EXPECT_EQ(l["model"], "gpt-4o-does-not-exist");
    served.insert(l.value("served_model", ""));
    EXPECT_GT(l["usage"]["prompt_tokens"].get<long>(), 0);
    EXPECT_EQ(l["params"]["json_schema"], true);
  }
  ASSERT_EQ(served.size(), 1u);
  const std::string model = *served.begin();
  EXPECT_FALSE(model.empty());
  EXPECT_NE(model, "gpt-4o-does-not-exist");
  // Warned once, and the tables name the served model.
  std::size_t first = r.out.find("the server answers as model");
  ASSERT_NE(first, std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("the server answers as model", first + 1), std::string::npos);
  EXPECT_NE(read_file(out / "tables.md").find(model), std::string::npos);

  // Without the schema the random model writes until --max-tokens: every answer is cut,
  // recorded as such, and not final.
  fs::path free = tmp.path() / "free";
  auto f = run(server.url(), free, "--method zero-shot,oracle --no-json-schema --max-tokens 24");
  EXPECT_EQ(f.exit_code, 0) << f.out;
  auto free_lines = last_lines(free / "results.jsonl");
  ASSERT_EQ(free_lines.size(), 8u);
  for (const auto& [k, l] : free_lines) {
    EXPECT_EQ(l["status"], "truncated") << l.dump();
    EXPECT_EQ(l["finish_reason"], "length");
    EXPECT_EQ(l["params"]["json_schema"], false);
    EXPECT_NE(l["reason"].get<std::string>().find("--max-tokens 24"), std::string::npos);
  }
}

// The tree task against the real server: llama-server takes the recursive schema (its
// grammar from $defs + $ref) and answers; each reply is parsed into a tree or recorded as
// unreadable with the reason, and the tables hold the tree rows. The random model's trees
// are meaningless, so the pipeline is what is checked. The bodies are the client's own:
// the same run exported with --batch-export (another cache, so nothing is a hit) gives the
// requests by their hash (custom_id), which is each line's request_hash, and they are
// valid against OpenAI's OpenAPI document.
TEST_F(LlamaRun, TreeTaskWithTheRecursiveSchema) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  const fs::path out = tmp.path() / "tree";
  auto r = run(server.url(), out, "--method zero-shot,oracle --task tree");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  const auto lines = last_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 8u) << r.out;
  std::set<std::string> hashes;
  for (const auto& [k, l] : lines) {
    SCOPED_TRACE(l.dump().substr(0, 600));
    EXPECT_EQ(l["task"], "tree");
    EXPECT_EQ(l["config"].get<std::string>().rfind("tree/", 0), 0u);
    EXPECT_EQ(l["params"]["json_schema"], true);
    ASSERT_TRUE(l.contains("raw_text"));  // the server answered every request
    hashes.insert(l["request_hash"].get<std::string>());
    const std::string status = l["status"];
    ASSERT_TRUE(status == "ok" || status == "parse_error" || status == "truncated") << status;
    if (l["parse_strategy"] != "none") {
      EXPECT_TRUE(l["tree"].is_array());
      ASSERT_TRUE(l.contains("tree_check"));
      if (l["tree_check"]["valid"] == false)
        EXPECT_NE(l["reason"].get<std::string>().find("invalid tree"), std::string::npos);
    } else {
      EXPECT_TRUE(l["tree"].is_null());
      EXPECT_FALSE(l["reason"].get<std::string>().empty());
    }
  }
  const std::string tables = read_file(out / "tables.md");
  EXPECT_NE(tables.find("Assembly trees"), std::string::npos);
  for (const char* row : {"| tree/zero-shot | run |", "| tree/oracle | run |", "| flat | floor |",
                          "| chain | floor |"})
    EXPECT_NE(tables.find(row), std::string::npos) << row << "\n" << tables;
  const json summary = json::parse(read_file(out / "summary.json"));
  ASSERT_TRUE(summary.contains("trees"));
  EXPECT_EQ(summary["trees"]["rows"].size(), 4u);

  const fs::path file = tmp.path() / "tree-requests.jsonl";
  auto e = run(server.url(), tmp.path() / "tree-export",
               "--method zero-shot,oracle --task tree --cache " +
                   quote(tmp.path() / "export-cache.sqlite") + " --batch-export " + quote(file));
  ASSERT_EQ(e.exit_code, 0) << e.out;
  const json format = PromptSet::load(PromptSet::default_dir()).response_format("tree");
  std::set<std::string> exported;
  std::ifstream in(file);
  for (std::string text; std::getline(in, text);) {
    const json line = json::parse(text);
    exported.insert(line["custom_id"].get<std::string>());
    EXPECT_EQ(line["body"]["response_format"], format);
  }
  EXPECT_EQ(exported, hashes);  // what was exported is what the server was sent
  RAR_REQUIRE_OPENAPI(doc);
  const auto v = test::validate_batch_lines({file});
  EXPECT_EQ(v.exit_code, 0) << v.out;
}

// Defect 1: a cut answer is asked again on resume and in a fresh --out (the cache does not
// replay it); a cut document is scored on its complete entries.
TEST_F(LlamaRun, CutAnswersAreAskedAgain) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "cut";
  const std::string flags = "--method zero-shot --no-json-schema --max-tokens 16";
  ASSERT_EQ(run(server.url(), out, flags).exit_code, 0);
  ASSERT_EQ(item_lines(out / "results.jsonl").size(), 4u);
  auto again = run(server.url(), out, flags);
  EXPECT_EQ(again.exit_code, 0) << again.out;
  EXPECT_NE(again.out.find("4 of 4 (config, item) pairs done now, 0 resumed"), std::string::npos)
      << again.out;
  std::vector<json> lines = item_lines(out / "results.jsonl");
  ASSERT_EQ(lines.size(), 8u);
  for (const json& l : lines) EXPECT_FALSE(l["cached"].get<bool>()) << l.dump();

  fs::path fresh = tmp.path() / "fresh";
  ASSERT_EQ(run(server.url(), fresh, flags).exit_code, 0);
  for (const json& l : item_lines(fresh / "results.jsonl")) EXPECT_FALSE(l["cached"].get<bool>());

  // With the schema, the document cut after its first entry closed: that entry is scored
  // and the line says it is partial. Greedy decoding repeats the uncut answer, so the cut
  // is placed from it: its completion tokens less the characters after the entry (one
  // byte-level token each), plus one.
  fs::path whole = tmp.path() / "whole";
  ASSERT_EQ(run(server.url(), whole, "--method oracle --no-cache --max-tokens 400", "Bench/applaro")
                .exit_code,
            0);
  json uncut = item_lines(whole / "results.jsonl").at(0);
  ASSERT_EQ(uncut["finish_reason"], "stop") << uncut.dump();
  const std::string text = uncut["raw_text"];
  std::size_t entry_end = text.rfind('}', text.rfind(']'));
  ASSERT_NE(entry_end, std::string::npos) << text;
  long cut = uncut["usage"]["completion_tokens"].get<long>() -
             static_cast<long>(text.size() - entry_end - 1) + 1;
  fs::path partial = tmp.path() / "partial";
  auto p = run(server.url(), partial,
               "--method oracle --no-cache --max-tokens " + std::to_string(cut), "Bench/applaro");
  EXPECT_EQ(p.exit_code, 0) << p.out;
  json l = item_lines(partial / "results.jsonl").at(0);
  EXPECT_EQ(l["status"], "truncated") << l.dump();
  EXPECT_EQ(l["partial"], true) << l.dump();
  EXPECT_EQ(l["parse_strategy"], "partial") << l.dump();
  EXPECT_NE(l["reason"].get<std::string>().find("complete entries before the cut"),
            std::string::npos);
  EXPECT_EQ(l["edges"], uncut["edges"]);  // what the uncut answer had, from its one entry
}

// max_completion_tokens (what newer OpenAI models require) carries the limit just as well.
TEST_F(LlamaRun, MaxCompletionTokensField) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "mct";
  auto r = run(server.url(), out,
               "--method zero-shot --no-json-schema --no-cache --max-tokens 12 "
               "--max-tokens-field max_completion_tokens",
               "Bench/applaro");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  json l = item_lines(out / "results.jsonl").at(0);
  EXPECT_EQ(l["finish_reason"], "length") << l.dump();
  EXPECT_EQ(l["usage"]["completion_tokens"], 12) << l.dump();
}

// Defect 2: a run cannot resume into results written with other request settings.
TEST_F(LlamaRun, SchemaChoiceIsInTheFingerprint) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "fp";
  ASSERT_EQ(run(server.url(), out, "--method oracle", "Bench/applaro").exit_code, 0);
  auto r = run(server.url(), out, "--method oracle --no-json-schema", "Bench/applaro");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("choose another --out"), std::string::npos) << r.out;
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 1u);
}

// Defect 3: a method that cannot run stops the run before any request, naming the flag.
TEST_F(LlamaRun, MissingClipWeightsFailThePreflight) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "clip";
  // The default retriever is CLIP; no weights exist here (and the cwd has no rar-clip/).
  std::string base = args(server.url(), out, "--method zero-shot,rag-images");
  base = std::regex_replace(base, std::regex("--rag-retriever thumbnail --rag-query overview"), "");
  auto r = test::run_command("cd " + quote(tmp.path()) + " && '" + RAR_EVAL_BIN + "' " + base);
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_NE(r.out.find("$RAR_CLIP_MODEL"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(out / "results.jsonl"));

  auto named = test::run_command("cd " + quote(tmp.path()) + " && '" + RAR_EVAL_BIN + "' " + base +
                                 " --clip-model /no/such/file.pt");
  EXPECT_EQ(named.exit_code, 2) << named.out;
  EXPECT_NE(named.out.find("/no/such/file.pt"), std::string::npos) << named.out;
  EXPECT_NE(named.out.find("--clip-model"), std::string::npos) << named.out;

  auto env = test::run_command("cd " + quote(tmp.path()) + " && RAR_CLIP_MODEL=/no/env/clip.pt '" +
                               RAR_EVAL_BIN + "' " + base);
  EXPECT_EQ(env.exit_code, 2) << env.out;
  EXPECT_NE(env.out.find("/no/env/clip.pt"), std::string::npos) << env.out;
  EXPECT_FALSE(fs::exists(out / "results.jsonl"));
}

// Defect 4: a wrong port fails in seconds; a context too small for the prompts trips the
// circuit breaker; API errors make the exit code non-zero.
// The closed loop's chooser sends its answer's schema as every method does: against the
// random model, whose free text never held a JSON object, every step's answer is now read
// (a step may still name a part that is not a good choice: that is the model's, not the
// reader's, failure).
TEST_F(LlamaRun, ClosedLoopAnswersInItsSchema) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  const fs::path out = tmp.path() / "sim";
  auto r = test::rar_eval("--data " + quote(data) + " --work " + quote(RAR_TEST_WORK_DIR) +
                          " sim --closed-loop --item Bench/applaro --base-url " + server.url() +
                          " --model tiny-vlm --api-key-env RAR_LLAMA_TEST_NO_KEY --max-pages 1 "
                          "--image-max-side 256 --max-tokens 200 --continue-after-invalid "
                          "--cache " +
                          quote(tmp.path() / "sim-cache.sqlite") + " --out " + quote(out));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const json ep = json::parse(read_file(out / "Bench_applaro.episode.json"));
  EXPECT_FALSE(ep["stop_reason"].get<std::string>().empty()) << ep.dump().substr(0, 400);
  for (const json& e : ep["chooser_errors"]) {
    const std::string error = e["error"];
    EXPECT_EQ(error.find("holds no JSON object"), std::string::npos) << e.dump();
    EXPECT_EQ(error.find("has no \"next_part\""), std::string::npos) << e.dump();
  }
  // Every question is in the log with the typed answer a results line records, read back
  // by the sim stage's reader: one per step, per chooser error and for a final done.
  const sim::EpisodeLogSummary back = sim::read_episode_log(out / "Bench_applaro.episode.json");
  const bool done = ep["stop_reason"].get<std::string>().rfind("chooser said done", 0) == 0;
  ASSERT_EQ(back.questions.size(),
            ep["steps"].size() + ep["chooser_errors"].size() + (done ? 1 : 0));
  for (std::size_t i = 0; i < back.questions.size(); ++i) {
    SCOPED_TRACE(i);
    const sim::Question& q = back.questions[i];
    ASSERT_TRUE(q.answer && q.request);
    const AnswerRecord& a = *q.answer;
    EXPECT_EQ(a.model, "tiny-vlm");
    EXPECT_FALSE(a.served_model.empty());
    EXPECT_EQ(a.request_hash.size(), 64u);
    EXPECT_FALSE(a.cached) << "a fresh cache";
    ASSERT_TRUE(a.params);
    EXPECT_EQ(a.params->max_tokens, 200);
    EXPECT_TRUE(a.params->json_schema);
    ASSERT_TRUE(a.raw_text) << "llama-server answered every question";
    EXPECT_GT(a.usage.prompt_tokens, 0);
    EXPECT_GT(a.usage.completion_tokens, 0);
    EXPECT_NE(a.parse_strategy, "");
    EXPECT_NE(a.parse_strategy, "none") << *a.raw_text;
    EXPECT_EQ(q.request->images, 3);  // one manual page, the overview, the screenshot
  }
}

TEST_F(LlamaRun, DeadEndpointAndSmallContextFailFast) {
  // 512 tokens of context are enough for the pre-flight, not for any method's prompt.
  LlamaServer small(tmp.path() / "small", "-c 512 --parallel 1");
  RAR_REQUIRE_LLAMA_SERVER(small);

  // A dead endpoint: refused at once, and not retried. A retry would wait at least 60 s
  // (half the 120 s backoff is fixed); a refused pre-flight takes well under 2 s.
  fs::path out = tmp.path() / "dead";
  test::DeadPort dead;
  auto t0 = Clock::now();
  auto r = run(dead.url(), out,
               "--method zero-shot --concurrency 4 --backoff-initial 120 --backoff-max 120");
  double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("pre-flight"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("cannot connect"), std::string::npos) << r.out;
  EXPECT_LT(seconds, 30) << "a dead endpoint was retried instead of failing at once";
  EXPECT_FALSE(fs::exists(out / "results.jsonl"));

  fs::path tiny = tmp.path() / "tiny";
  auto s = run(small.url(), tiny,
               "--method zero-shot,oracle --concurrency 1 "
               "--max-consecutive-errors 3");
  EXPECT_EQ(s.exit_code, 1) << s.out;
  EXPECT_NE(s.out.find("3 pairs in a row ended in api_error"), std::string::npos) << s.out;
  EXPECT_NE(s.out.find("run the same command to resume"), std::string::npos) << s.out;
  std::vector<json> lines = item_lines(tiny / "results.jsonl");
  EXPECT_EQ(lines.size(), 3u);
  for (const json& l : lines) {
    EXPECT_EQ(l["status"], "api_error");
    EXPECT_EQ(l["http_status"], 400) << l.dump();
    EXPECT_EQ(l["attempts"], 1) << "a 400 is not retried";
  }
  // Without the breaker every pair is tried; the exit code and the last line say so.
  fs::path all = tmp.path() / "all";
  auto a = run(small.url(), all, "--method oracle --max-consecutive-errors 0");
  EXPECT_EQ(a.exit_code, 1) << a.out;
  EXPECT_NE(a.out.find("API errors 4"), std::string::npos) << a.out;
}

// Defect 6 and 7: latency of the answering attempt and the elapsed time of the pair are
// both written; tokens and cost have one basis each: billed now vs. the table's list price.
TEST_F(LlamaRun, LatencyTokensAndCostOnOneBasis) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  // A price for whatever name the server answers as: ask it first.
  fs::path probe = tmp.path() / "probe";
  ASSERT_EQ(run(server.url(), probe, "--method oracle --no-cache", "Bench/applaro").exit_code, 0);
  std::string served = item_lines(probe / "results.jsonl").at(0)["served_model"];
  fs::path cfg = tmp.path() / "run.toml";
  std::ofstream(cfg) << "[prices.\"" << served
                     << "\"]\ninput_per_mtok = 2.5\noutput_per_mtok = 10.0\n"
                        "cached_input_per_mtok = 1.25\n";

  fs::path first = tmp.path() / "first";
  auto r = run(server.url(), first, "--method zero-shot,oracle --config " + quote(cfg));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  double billed = 0;
  long prompt = 0, completion = 0, cached_prompt = 0;
  for (const json& l : item_lines(first / "results.jsonl")) {
    EXPECT_FALSE(l["cached"].get<bool>());
    EXPECT_GE(l["elapsed_s"].get<double>(), l["latency_s"].get<double>());
    EXPECT_GT(l["latency_s"].get<double>(), 0);
    const json& u = l["usage"];
    prompt += u["prompt_tokens"].get<long>();
    cached_prompt += u["cached_prompt_tokens"].get<long>();
    completion += u["completion_tokens"].get<long>();
    // The price formula, written out: cached prompt tokens at the cached rate.
    double expect =
        ((u["prompt_tokens"].get<long>() - u["cached_prompt_tokens"].get<long>()) * 2.5 +
         u["cached_prompt_tokens"].get<long>() * 1.25 + u["completion_tokens"].get<long>() * 10.0) /
        1e6;
    EXPECT_NEAR(l["cost_usd"].get<double>(), expect, 1e-12);
    billed += expect;
  }
  EXPECT_NE(r.out.find(fmt::format("billed now: 8 answers from the server, {} prompt tokens ({} "
                                   "of them cached by the server) + {} completion tokens, $",
                                   prompt, cached_prompt, completion)),
            std::string::npos)
      << r.out;
  std::smatch now;
  ASSERT_TRUE(
      std::regex_search(r.out, now, std::regex(R"(completion tokens, \$([0-9.]+) at list)")))
      << r.out;
  EXPECT_NEAR(std::stod(now[1]), billed, 1.01e-4) << r.out;
  EXPECT_NE(r.out.find("model latency p50"), std::string::npos);
  EXPECT_NE(r.out.find("wall time"), std::string::npos);

  // A fresh --out answered from the cache bills nothing now; its table shows the same list
  // price as the first run's.
  fs::path second = tmp.path() / "second";
  auto c = run(server.url(), second, "--method zero-shot,oracle --config " + quote(cfg));
  ASSERT_EQ(c.exit_code, 0) << c.out;
  EXPECT_NE(c.out.find("billed now: 0 answers from the server, 0 prompt tokens (0 of them "
                       "cached by the server) + 0 completion tokens, $0.0000 at list price; 8 "
                       "cache hits (list price $"),
            std::string::npos)
      << c.out;
  // The same sum in another order: equal to the printed 4 decimals, give or take one.
  std::smatch hits;
  ASSERT_TRUE(
      std::regex_search(c.out, hits, std::regex(R"(8 cache hits \(list price \$([0-9.]+))")))
      << c.out;
  EXPECT_NEAR(std::stod(hits[1]), billed, 1.01e-4) << c.out << "\nthe first run:\n" << r.out;
  EXPECT_EQ(read_file(second / "tables.md"), read_file(first / "tables.md"));
}

// The cost estimate before the first request against a real server: it counts the
// requests the run sends, and its prompt tokens are compared with what llama-server reports
// (printed: the tiny model's byte-level tokenizer makes about one token per character, not
// four, and its projector 16 tokens per image, not OpenAI's 85 or more).
TEST_F(LlamaRun, TheEstimateAgainstTheTokensTheServerReports) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path out = tmp.path() / "estimate";
  for (const char* detail : {"low", "high"}) {
    const fs::path o = out / detail;
    auto r = run(server.url(), o,
                 std::string("--method zero-shot,oracle --no-cache --detail ") + detail);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    std::smatch m;
    ASSERT_TRUE(std::regex_search(
        r.out, m,
        std::regex(
            R"(estimate: (\d+) requests, (\d+) prompt tokens \((\d+) text, (\d+) in (\d+) images\))")))
        << r.out;
    const std::vector<json> lines = item_lines(o / "results.jsonl");
    EXPECT_EQ(std::stol(m[1]), static_cast<long>(lines.size()));
    long reported = 0, images = 0;
    for (const json& l : lines) {
      reported += l["usage"]["prompt_tokens"].get<long>();
      images += l["images"].get<long>();
    }
    EXPECT_EQ(std::stol(m[5]), images);
    ASSERT_GT(reported, 0);
    std::printf(
        "detail %s: estimate %ld prompt tokens (%ld text, %ld images), llama-server %ld: ratio "
        "%.3f\n",
        detail, std::stol(m[2]), std::stol(m[3]), std::stol(m[4]), reported,
        std::stod(m[2]) / static_cast<double>(reported));
  }
}

// Defect 8: streamed answers carry usage from the final chunk and score like the others;
// the stream flag does not change the request's identity.
TEST_F(LlamaRun, StreamedAnswers) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path plain = tmp.path() / "plain";
  ASSERT_EQ(run(server.url(), plain, "--method zero-shot,oracle --no-cache").exit_code, 0);
  fs::path streamed = tmp.path() / "streamed";
  auto r = run(server.url(), streamed, "--method zero-shot,oracle --no-cache --stream");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  auto a = last_lines(plain / "results.jsonl");
  auto b = last_lines(streamed / "results.jsonl");
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [k, l] : b) {
    EXPECT_EQ(l["params"]["stream"], true);
    EXPECT_GT(l["usage"]["prompt_tokens"].get<long>(), 0) << l.dump();
    EXPECT_GT(l["usage"]["completion_tokens"].get<long>(), 0) << l.dump();
    EXPECT_FALSE(l["finish_reason"].get<std::string>().empty());
    EXPECT_EQ(l["request_hash"], a.at(k)["request_hash"]);
    EXPECT_EQ(l["usage"]["prompt_tokens"], a.at(k)["usage"]["prompt_tokens"]);
  }
}

// More requests in flight than the server has slots queue at the server; a server killed
// mid-run and restarted, and rar-eval SIGKILLed, each resume to the uninterrupted tables.
TEST_F(LlamaRun, ConcurrencyKillsAndRestartsResumeToTheSameTables) {
  std::unique_ptr<LlamaServer> owned = fixed_port_server(tmp.path() / "srv");
  LlamaServer& server = *owned;
  RAR_REQUIRE_LLAMA_SERVER(server);
  {
    int low = 32768, high = 60999;
    std::ifstream("/proc/sys/net/ipv4/ip_local_port_range") >> low >> high;
    const std::string& url = server.url();
    EXPECT_LT(std::stoi(url.substr(url.rfind(':') + 1)), low) << "not below the ephemeral range";
  }
  const std::string methods = "--method zero-shot,cover-page,oracle --k 1 --no-cache ";
  fs::path whole = tmp.path() / "whole";
  auto w = run(server.url(), whole, methods + "--concurrency 6");
  ASSERT_EQ(w.exit_code, 0) << w.out;
  ASSERT_EQ(item_lines(whole / "results.jsonl").size(), 12u);

  // The server dies after the first lines; restarted on the same port, retries resume.
  // Forty retries wait 20 s at least (each at least half of its backoff, capped at 1 s):
  // ten times what a restart takes on a loaded machine (0.2 s unloaded).
  fs::path restarted = tmp.path() / "restarted";
  pid_t pid = fork();
  if (pid == 0) {
    std::string cmd = std::string("exec '") + RAR_EVAL_BIN + "' " +
                      args(server.url(), restarted,
                           methods +
                               "--concurrency 1 --max-retries 40 --backoff-initial 0.5 "
                               "--backoff-max 1") +
                      " > " + quote(tmp.path() / "restarted.log") + " 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  for (int i = 0; i < 600 && item_lines(restarted / "results.jsonl").size() < 3; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  server.kill9();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  ASSERT_TRUE(server.restart()) << server.log();
  int status = 0;
  ::waitpid(pid, &status, 0);
  std::string log = read_file(tmp.path() / "restarted.log");
  ASSERT_TRUE(WIFEXITED(status)) << log;
  EXPECT_EQ(WEXITSTATUS(status), 0) << log;
  int retried = 0;
  for (const json& l : item_lines(restarted / "results.jsonl")) {
    retried += l["attempts"].get<int>() > 1;
    if (l["attempts"].get<int>() > 1)  // the waits between attempts are in elapsed_s only
      EXPECT_GT(l["elapsed_s"].get<double>(), l["latency_s"].get<double>() + 0.2) << l.dump();
  }
  EXPECT_GE(retried, 1) << "no request met the dead server; nothing was tested\n" << log;
  EXPECT_EQ(read_file(restarted / "tables.md"), read_file(whole / "tables.md"));

  // rar-eval itself SIGKILLed mid-run, then the same command.
  fs::path killed = tmp.path() / "killed";
  pid = fork();
  if (pid == 0) {
    std::string cmd = std::string("exec '") + RAR_EVAL_BIN + "' " +
                      args(server.url(), killed, methods + "--concurrency 1") + " > /dev/null 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  for (int i = 0; i < 600 && item_lines(killed / "results.jsonl").size() < 2; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ::kill(pid, SIGKILL);
  ::waitpid(pid, &status, 0);
  std::size_t kept = item_lines(killed / "results.jsonl").size();
  EXPECT_LT(kept, 12u) << "the run finished before it was killed; nothing was tested";
  auto resumed = run(server.url(), killed, methods + "--concurrency 1");
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_NE(resumed.out.find(std::to_string(kept) + " resumed"), std::string::npos) << resumed.out;
  EXPECT_EQ(read_file(killed / "tables.md"), read_file(whole / "tables.md"));
}

// --samples 3 at temperature 0.8 with a seed against a real server: three lines per pair
// sent seeds 11, 12, 13, answers that vary between samples, every sample cached under its
// own key (a second run asks nothing), and rar-eval SIGKILLed mid-run resumed to the tables
// of the uninterrupted run.
TEST_F(LlamaRun, SamplesVaryBySeedAreCachedAndResumeAfterKillNine) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  const std::string flags =
      "--method zero-shot --temperature 0.8 --seed 11 --samples 3 --concurrency 1 ";
  fs::path whole = tmp.path() / "whole";
  auto w = run(server.url(), whole, flags);
  ASSERT_EQ(w.exit_code, 0) << w.out;
  const std::vector<json> lines = item_lines(whole / "results.jsonl");
  ASSERT_EQ(lines.size(), 12u);
  std::map<std::string, std::set<std::string>> texts;
  std::map<std::string, std::set<int>> samples;
  for (const json& l : lines) {
    const int s = l.value("sample", 0);
    samples[l["item"].get<std::string>()].insert(s);
    EXPECT_EQ(l["params"]["seed"], 11 + s) << l.dump();
    EXPECT_EQ(l["params"]["temperature"], 0.8) << l.dump();
    texts[l["item"].get<std::string>()].insert(l.value("raw_text", std::string()));
  }
  std::size_t varied = 0;
  for (const auto& [item, s] : samples) {
    EXPECT_EQ(s, (std::set<int>{0, 1, 2})) << item;
    varied += texts[item].size() > 1;
  }
  EXPECT_GE(varied, 1u) << "no item's samples differ at temperature 0.8 with three seeds";
  EXPECT_NE(read_file(whole / "tables.md").find("## Repeated samples"), std::string::npos);

  // Every sample from the cache: all twelve lines cached, the same tables.
  fs::path again = tmp.path() / "again";
  ASSERT_EQ(run(server.url(), again, flags).exit_code, 0);
  for (const json& l : item_lines(again / "results.jsonl"))
    EXPECT_TRUE(l["cached"].get<bool>()) << l.dump();
  EXPECT_EQ(read_file(again / "tables.md"), read_file(whole / "tables.md"));

  // Killed mid-run without the cache, then the same command: the seeded answers again.
  fs::path killed = tmp.path() / "killed";
  const std::string uncached = flags + "--no-cache";
  pid_t pid = fork();
  if (pid == 0) {
    std::string cmd = std::string("exec '") + RAR_EVAL_BIN + "' " +
                      args(server.url(), killed, uncached) + " > /dev/null 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  for (int i = 0; i < 1000 && item_lines(killed / "results.jsonl").size() < 2; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ::kill(pid, SIGKILL);
  int status = 0;
  ::waitpid(pid, &status, 0);
  const std::size_t kept = item_lines(killed / "results.jsonl").size();
  EXPECT_LT(kept, 12u) << "the run finished before it was killed; nothing was tested";
  auto resumed = run(server.url(), killed, uncached);
  ASSERT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_NE(resumed.out.find(std::to_string(kept) + " resumed"), std::string::npos) << resumed.out;
  EXPECT_EQ(read_file(killed / "tables.md"), read_file(whole / "tables.md"));
}

// The server's --api-key: the right key works, a wrong one fails the pre-flight at once.
TEST_F(LlamaRun, ApiKeyRightAndWrong) {
  LlamaServer server(tmp.path() / "srv", "--api-key sk-llama-test-4b1d");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path ok = tmp.path() / "ok";
  auto r = test::run_command(
      "RAR_LLAMA_KEY=sk-llama-test-4b1d '" + std::string(RAR_EVAL_BIN) + "' " +
      args(server.url(), ok, "--method oracle --api-key-env RAR_LLAMA_KEY", "Bench/applaro"));
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(item_lines(ok / "results.jsonl").at(0)["status"], "ok");

  fs::path bad = tmp.path() / "bad";
  auto w = test::run_command(
      "RAR_LLAMA_KEY=sk-wrong-key-9c8e '" + std::string(RAR_EVAL_BIN) + "' " +
      args(server.url(), bad, "--method oracle --api-key-env RAR_LLAMA_KEY", "Bench/applaro"));
  EXPECT_EQ(w.exit_code, 1) << w.out;
  EXPECT_NE(w.out.find("HTTP 401"), std::string::npos) << w.out;
  EXPECT_NE(w.out.find("RAR_LLAMA_KEY"), std::string::npos) << w.out;
  EXPECT_EQ(w.out.find("sk-wrong-key-9c8e"), std::string::npos) << "the key was printed";
  EXPECT_FALSE(fs::exists(bad / "results.jsonl"));
}

// Defects 10 and 11: --limit and whole categories select items; a report over two runs of
// different items scores each method on its own items and labels the second run.
TEST_F(LlamaRun, ItemSelectionAndReportsOverRunsOfDifferentItems) {
  LlamaServer server(tmp.path() / "srv");
  RAR_REQUIRE_LLAMA_SERVER(server);
  fs::path a = tmp.path() / "runA";
  auto ra = run(server.url(), a, "--method oracle --limit 3", "all");
  ASSERT_EQ(ra.exit_code, 0) << ra.out;
  EXPECT_EQ(item_lines(a / "results.jsonl").size(), 3u);
  fs::path b = tmp.path() / "runB";
  auto rb = run(server.url(), b, "--method oracle", "Shelf");
  ASSERT_EQ(rb.exit_code, 0) << rb.out;
  std::set<std::string> shelves;
  for (const json& l : item_lines(b / "results.jsonl")) {
    EXPECT_EQ(l["category"], "Shelf");
    shelves.insert(l["item"].get<std::string>());
  }
  EXPECT_EQ(shelves.size(), 3u);  // the dataset's three shelves

  auto num = run(server.url(), tmp.path() / "num", "--method oracle", "5");
  EXPECT_NE(num.exit_code, 0);
  EXPECT_NE(num.out.find("--limit 5"), std::string::npos) << num.out;
  auto shard = run(server.url(), tmp.path() / "shard", "--method oracle --shard 5/2");
  EXPECT_EQ(shard.exit_code, 2) << shard.out;

  fs::path report = tmp.path() / "report";
  auto rep = test::rar_eval("--data " + quote(data) + " report --results " + quote(a) +
                            " --results " + quote(b) + " --out " + quote(report));
  ASSERT_EQ(rep.exit_code, 0) << rep.out;
  std::string md = read_file(report / "report.md");
  EXPECT_NE(md.find("runB"), std::string::npos) << md;  // the second run's method is labelled
}

}  // namespace
}  // namespace rar
