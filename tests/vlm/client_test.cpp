// VlmClient against the fake server over real HTTP on 127.0.0.1: answers, every scripted
// fault, the cache, credentials, limits and cancellation; the served model, cut answers,
// prompt-cache pricing, streaming (SSE, idle timeout) and the endpoint pre-flight check.
//
// Timing: this suite runs on two loaded cores and under ASan (Debug), where an ordinary
// request can take a second. No wall-clock bound decides a test unless time is what it
// tests, and then the bound is at least 10x from both what is expected and what a failure
// would take (a slow answer 60 s against a timeout of 3 s, a bound of 30 s where a
// correct client takes well under a second and a broken one waits 60 s). A dead endpoint
// is a test::DeadPort (bound, never listened on, held for the test's life), never a port
// that was merely released.
#include <arpa/inet.h>
#include <grp.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "captured_log.hpp"
#include "fake_vlm_server.hpp"
#include "rar/image.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"
#include "sqlite_fault.hpp"
#include "support.hpp"
#include "vlm/cache.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::FakeExpectations;
using test::FakeReply;
using test::FakeVlmServer;

class TempDir {
 public:
  TempDir() {
    std::string tmpl = (fs::temp_directory_path() / "rar-vlm-test-XXXXXX").string();
    path_ = mkdtemp(tmpl.data());
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// A synthetic picture: a gradient with a red rectangle, w x h, as a PNG (stored, not
// compressed, when `stored`: then the file's size depends on w and h alone).
fs::path make_image(const fs::path& dir, const std::string& name, int w, int h,
                    bool stored = false) {
  Image img;
  img.width = w;
  img.height = h;
  img.channels = 3;
  img.data.resize(static_cast<std::size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool inside = x >= w / 4 && x < w / 4 + w / 2 && y >= h / 4 && y < h / 4 + h / 2;
      std::uint8_t* p = img.data.data() + (static_cast<std::size_t>(y) * w + x) * 3;
      p[0] = inside ? 255 : 128;
      p[1] = inside ? 0 : static_cast<std::uint8_t>(y * 255 / h);
      p[2] = inside ? 0 : static_cast<std::uint8_t>(x * 255 / w);
    }
  fs::path p = dir / name;
  write_png(p, img, stored ? 0 : 6);
  return p;
}

class ClientTest : public ::testing::Test {
 protected:
  void SetUp() override {
    image_a = make_image(dir.path(), "a.png", 640, 480);
    image_b = make_image(dir.path(), "b.png", 300, 900);
  }

  EndpointOptions endpoint() const {
    EndpointOptions e;
    e.base_url = server.base_url();
    e.model = "fake-vlm";
    e.api_key_env = "";
    e.backoff_initial_s = 0.01;
    e.backoff_max_s = 0.05;
    e.timeout_s = 10;
    e.max_retries = 3;
    return e;
  }

  ChatRequest request(const std::string& text = "Parts: part_0 part_1 part_2 part_3") const {
    ChatRequest r;
    r.messages.push_back({"system", {{"You list connections.", {}}}});
    r.messages.push_back({"user", {{text, {}}, {"", image_a}, {"overview", {}}, {"", image_b}}});
    return r;
  }

  TempDir dir;
  FakeVlmServer server;
  fs::path image_a, image_b;
};

TEST_F(ClientTest, AnswersAndRecordsUsage) {
  server.set_expectations({.images = 2});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.text,
            FakeVlmServer::default_answer("Parts: part_0 part_1 part_2 part_3\noverview\n"));
  EXPECT_EQ(r.finish_reason, "stop");
  EXPECT_GT(r.usage.prompt_tokens, 0);
  EXPECT_GT(r.usage.completion_tokens, 0);
  EXPECT_EQ(r.attempts, 1);
  EXPECT_FALSE(r.cached);
  EXPECT_EQ(r.request_hash.size(), 64u);
  ASSERT_EQ(server.request_count(), 1);
  EXPECT_EQ(server.invalid_count(), 0) << server.requests()[0].problem;
  EXPECT_EQ(server.requests()[0].images, 2);
}

TEST_F(ClientTest, ServerRefusesWrongParameters) {
  // The fake checks what it is sent: a client sending temperature 0.7 is refused (400),
  // which the client reports without retrying.
  EndpointOptions e = endpoint();
  e.temperature = 0.7;
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.attempts, 1);
  EXPECT_NE(r.error.find("HTTP 400"), std::string::npos) << r.error;
  EXPECT_NE(r.error.find("temperature"), std::string::npos) << r.error;
}

TEST_F(ClientTest, PriceTableGivesCost) {
  EndpointOptions e = endpoint();
  e.prices["fake-vlm"] = {2.5, 10.0};
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok);
  EXPECT_TRUE(r.cost_known);
  EXPECT_DOUBLE_EQ(r.cost_usd,
                   (r.usage.prompt_tokens * 2.5 + r.usage.completion_tokens * 10.0) / 1e6);
}

struct FaultCase {
  const char* name;
  FakeReply::Kind kind;
};
void PrintTo(const FaultCase& c, std::ostream* os) { *os << c.name; }

class FaultTest : public ClientTest, public ::testing::WithParamInterface<FaultCase> {};

TEST_P(FaultTest, RetriedThenOk) {
  server.script({{GetParam().kind, "", 0, 0}});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << GetParam().name << ": " << r.error;
  EXPECT_EQ(r.attempts, 2) << GetParam().name;
  EXPECT_EQ(server.request_count(), 2);
  EXPECT_EQ(r.finish_reason, "stop");
}

INSTANTIATE_TEST_SUITE_P(Faults, FaultTest,
                         ::testing::Values(FaultCase{"429", FakeReply::kStatus429},
                                           FaultCase{"500", FakeReply::kStatus500},
                                           FaultCase{"drop", FakeReply::kDrop},
                                           FaultCase{"truncated", FakeReply::kTruncated},
                                           FaultCase{"html", FakeReply::kHtml},
                                           FaultCase{"empty", FakeReply::kEmptyChoices}),
                         [](const auto& info) { return std::string(info.param.name); });

TEST_F(ClientTest, HonoursRetryAfter) {
  server.script({{FakeReply::kStatus429, "", 1.0, 0}});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.attempts, 2);
  // Backoff alone would wait <= 0.05 s; the server asked for 1 s.
  EXPECT_GE(r.elapsed_s, 0.95);
}

TEST_F(ClientTest, SlowAnswerPastTheTimeoutIsRetried) {
  // The retried request (two images) must be answered within the timeout: 3 s is far above
  // an ordinary answer even under ASan, and the slow answer takes 20 times as long.
  EndpointOptions e = endpoint();
  e.timeout_s = 3;
  server.script({{FakeReply::kSlow, "", 0, 60}});
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.attempts, 2);
}

TEST_F(ClientTest, GivesUpAfterMaxRetriesWithTheReason) {
  EndpointOptions e = endpoint();
  e.max_retries = 2;
  server.script({{FakeReply::kStatus500}, {FakeReply::kStatus500}, {FakeReply::kStatus500}});
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.attempts, 3);
  EXPECT_EQ(r.http_status, 500);
  EXPECT_NE(r.error.find("HTTP 500"), std::string::npos) << r.error;
  EXPECT_NE(r.error.find("gave up after 3 attempts"), std::string::npos) << r.error;
}

TEST_F(ClientTest, ClientErrorsAreNotRetried) {
  server.script({{FakeReply::kStatus400}});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.attempts, 1);
  EXPECT_NE(r.error.find("Invalid image"), std::string::npos) << r.error;
}

// docs/RELIABILITY.md: an error body that is not UTF-8 (or has control characters) becomes
// an ASCII excerpt: bytes above 0x7f are '?', control characters spaces.
TEST_F(ClientTest, ErrorBodyThatIsNotUtf8BecomesAnAsciiExcerpt) {
  server.script({{FakeReply::kStatus400,
                  "bad \xff\xfe\x01"
                  "body \xc3\x28 end"}});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_FALSE(r.ok);
  EXPECT_EQ(r.http_status, 400);
  EXPECT_NE(r.error.find("bad ?? body ?( end"), std::string::npos) << r.error;
  for (char c : r.error) {
    EXPECT_LT(static_cast<unsigned char>(c), 0x80) << r.error;
    EXPECT_GE(static_cast<unsigned char>(c), 0x20) << r.error;
  }
  EXPECT_NO_THROW((void)nlohmann::json(r.error).dump());  // strict dump: valid UTF-8
}

TEST_F(ClientTest, LengthFinishIsAnAnswerMarkedLength) {
  server.script({{FakeReply::kLength}});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.finish_reason, "length");
  EXPECT_EQ(r.attempts, 1);
}

TEST_F(ClientTest, CacheHitsAreMarkedAndNotLatency) {
  CacheOptions cache{dir.path() / "cache" / "responses.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  ChatResult first = client.complete(request());
  ASSERT_TRUE(first.ok);
  EXPECT_FALSE(first.cached);
  EXPECT_GT(first.latency_s, 0);
  ChatResult second = client.complete(request());
  ASSERT_TRUE(second.ok);
  EXPECT_TRUE(second.cached);
  EXPECT_EQ(second.latency_s, 0);
  EXPECT_EQ(second.attempts, 0);
  EXPECT_EQ(second.text, first.text);
  EXPECT_EQ(second.usage.prompt_tokens, first.usage.prompt_tokens);
  EXPECT_EQ(second.request_hash, first.request_hash);
  EXPECT_EQ(server.request_count(), 1);

  struct stat st {};
  ASSERT_EQ(::stat(cache.path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);

  // A new client (a new process, in effect) reads the same file.
  VlmClient again(endpoint(), cache, dir.path() / "work");
  EXPECT_TRUE(again.complete(request()).cached);
  EXPECT_EQ(server.request_count(), 1);
}

TEST_F(ClientTest, FailuresAreNotCached) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  server.script({{FakeReply::kStatus400}});
  EXPECT_FALSE(client.complete(request()).ok);
  ChatResult r = client.complete(request());
  EXPECT_TRUE(r.ok);
  EXPECT_FALSE(r.cached);
  EXPECT_EQ(server.request_count(), 2);
}

TEST_F(ClientTest, NoCacheAndRefresh) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  { VlmClient(endpoint(), cache, dir.path() / "work").complete(request()); }
  EXPECT_EQ(server.request_count(), 1);
  VlmClient off(endpoint(), {cache.path, CacheMode::kOff}, dir.path() / "work");
  EXPECT_FALSE(off.complete(request()).cached);
  VlmClient refresh(endpoint(), {cache.path, CacheMode::kRefresh}, dir.path() / "work");
  EXPECT_FALSE(refresh.complete(request()).cached);
  EXPECT_EQ(server.request_count(), 3);
  VlmClient use(endpoint(), cache, dir.path() / "work");
  EXPECT_TRUE(use.complete(request()).cached);
  EXPECT_EQ(server.request_count(), 3);
}

int count_of(const std::string& text, const std::string& what) {
  int n = 0;
  for (std::size_t p = 0; (p = text.find(what, p)) != std::string::npos; p += what.size()) ++n;
  return n;
}

// The cache is an optimisation: a write that fails (a full disk, a read-only database)
// keeps the answer, which was received and paid for, and warns once with the reason.
TEST_F(ClientTest, AFailedCacheWriteKeepsTheAnswerAndWarnsOnce) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  test::fail_cache_writes(cache.path, "database or disk is full (injected)");
  test::CapturedLog log;
  VlmClient client(endpoint(), cache, dir.path() / "work");
  for (const char* text : {"Parts: part_0 part_1", "Parts: part_0 part_1 part_2"}) {
    ChatResult r;
    ASSERT_NO_THROW(r = client.complete(request(text)));
    ASSERT_TRUE(r.ok) << r.error;
    EXPECT_FALSE(r.cached);
    EXPECT_EQ(r.attempts, 1);  // the answer is not asked for again either
    EXPECT_FALSE(r.text.empty());
  }
  EXPECT_EQ(server.request_count(), 2);
  const std::string warned = log.text();
  EXPECT_EQ(count_of(warned, "database or disk is full (injected)"), 1) << warned;
  EXPECT_NE(warned.find(cache.path.string()), std::string::npos) << warned;
  EXPECT_NE(warned.find("kept"), std::string::npos) << warned;
}

// Opening a cache the file system will not let us write (a read-only work dir) says that,
// and why; "not a rar-eval cache?" is kept for a file that is not SQLite. Run in a child
// process, as the unprivileged user nobody when the test runs as root (who writes to
// read-only directories anyway).
std::string open_cache_as_nobody(const fs::path& path) {
  int fds[2];
  if (::pipe(fds) != 0) return "pipe failed";
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(fds[0]);
    std::string said = "opened";
    if (::geteuid() == 0 &&
        (::setgroups(0, nullptr) != 0 || ::setresgid(65534, 65534, 65534) != 0 ||
         ::setresuid(65534, 65534, 65534) != 0))
      said = "cannot drop privileges";
    else
      try {
        vlm_detail::ResponseCache cache(path);
        cache.put("k", "m", "{}");
      } catch (const std::exception& e) {
        said = e.what();
      }
    (void)!::write(fds[1], said.data(), said.size());
    ::_exit(0);
  }
  ::close(fds[1]);
  std::string out;
  char buf[4096];
  for (ssize_t n; (n = ::read(fds[0], buf, sizeof buf)) > 0;) out.append(buf, n);
  ::close(fds[0]);
  ::waitpid(pid, nullptr, 0);
  return out;
}

TEST(ResponseCacheOpen, ReadOnlyDirSaysTheCacheCannotBeWrittenAndWhy) {
  TempDir tmp;
  fs::permissions(tmp.path(), fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                                  fs::perms::others_read | fs::perms::others_exec);
  const fs::path ro = tmp.path() / "work";
  fs::create_directories(ro);
  // A cache that exists and is the user's own, in a directory it cannot write.
  { vlm_detail::ResponseCache(ro / "existing.sqlite").put("k0", "m", "{}"); }
  if (::geteuid() == 0)  // the child drops to nobody: the file must be its own
    ASSERT_EQ(::chown((ro / "existing.sqlite").c_str(), 65534, 65534), 0);
  fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec | fs::perms::group_read |
                          fs::perms::group_exec | fs::perms::others_read | fs::perms::others_exec);
  for (const char* name : {"existing.sqlite", "new.sqlite"}) {
    const std::string said = open_cache_as_nobody(ro / name);
    EXPECT_NE(said.find("cannot be written: "), std::string::npos) << name << ": " << said;
    EXPECT_NE(said.find("read-only or full"), std::string::npos) << name << ": " << said;
    EXPECT_EQ(said.find("not a rar-eval cache"), std::string::npos) << name << ": " << said;
  }
  fs::permissions(ro, fs::perms::owner_all);
  // A file that is not a database keeps its own hint.
  std::ofstream(ro / "notes.sqlite") << std::string(4096, 'x');
  try {
    vlm_detail::ResponseCache c(ro / "notes.sqlite");
    ADD_FAILURE() << "a text file was opened as a cache";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("not a rar-eval cache?"), std::string::npos) << e.what();
  }
}

TEST_F(ClientTest, RequestHashCoversParametersTextAndImageBytes) {
  VlmClient client(endpoint(), {}, dir.path() / "work");
  std::string h = client.request_hash(request());
  EXPECT_EQ(h, client.request_hash(request()));
  EXPECT_NE(h, client.request_hash(request("other text")));
  EndpointOptions e = endpoint();
  e.max_tokens = 1000;
  VlmClient other(e, {}, dir.path() / "work");
  EXPECT_NE(h, other.request_hash(request()));
  // Same path, new pixels: a new hash.
  make_image(dir.path(), "a.png", 641, 480);
  VlmClient fresh(endpoint(), {}, dir.path() / "work");
  EXPECT_NE(h, fresh.request_hash(request()));
  EXPECT_EQ(server.request_count(), 0);
}

// Encoded images are named by the content of the source file and the encoding options, not
// by its path, size or mtime: the same bytes under two names share one encoding, and new
// bytes of the same size under the same name with the mtime put back get a new one, in the
// same client and in a fresh one.
TEST_F(ClientTest, EncodedImagesAreKeyedByContent) {
  auto encodings = [&] {
    std::vector<std::string> names;
    for (const auto& f : fs::directory_iterator(dir.path() / "work" / "vlm-images"))
      names.push_back(f.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  };
  auto one_image = [](const fs::path& p) {
    ChatRequest r;
    r.messages.push_back({"user", {{"Parts: part_0 part_1", {}}, {"", p}}});
    return r;
  };
  // BMP: the file's size depends only on the picture's size, not on its pixels.
  fs::path pic = make_image(dir.path(), "x.png", 64, 48, /*stored=*/true);
  fs::path copy = dir.path() / "copy-of-x.png";
  fs::copy_file(pic, copy);
  VlmClient client(endpoint(), {}, dir.path() / "work");
  std::string h = client.request_hash(one_image(pic));
  EXPECT_EQ(h, client.request_hash(one_image(copy)));
  auto first = encodings();
  EXPECT_EQ(first.size(), 1u);

  // Other pixels, same size, same path, same mtime.
  std::string before = read_file(pic);
  auto mtime = fs::last_write_time(pic);
  Image other;
  other.width = 64;
  other.height = 48;
  other.channels = 3;
  other.data.assign(64 * 48 * 3, 200);
  write_png(pic, other, 0);
  fs::last_write_time(pic, mtime);
  ASSERT_EQ(fs::file_size(pic), before.size());
  ASSERT_NE(read_file(pic), before);
  ASSERT_EQ(fs::last_write_time(pic), mtime);
  std::string changed = client.request_hash(one_image(pic));
  EXPECT_NE(h, changed);
  EXPECT_EQ(encodings().size(), 2u);
  VlmClient fresh(endpoint(), {}, dir.path() / "work");
  EXPECT_EQ(changed, fresh.request_hash(one_image(pic)));
  EXPECT_EQ(h, fresh.request_hash(one_image(copy)));  // the copy still has the old bytes
  EXPECT_EQ(encodings().size(), 2u);

  // Other encoding options: another encoding of the same bytes.
  EndpointOptions e = endpoint();
  e.images.format = "png";
  VlmClient png(e, {}, dir.path() / "work");
  png.request_hash(one_image(copy));
  EXPECT_EQ(encodings().size(), 3u);
  EXPECT_EQ(server.request_count(), 0);
}

TEST_F(ClientTest, ApiKeyIsSentButNeverWritten) {
  const std::string key = "sk-test-9f8e7d6c5b4a-SECRET";
  ::setenv("RAR_TEST_VLM_KEY", key.c_str(), 1);
  server.set_expectations({.api_key = key});
  EndpointOptions e = endpoint();
  e.api_key_env = "RAR_TEST_VLM_KEY";
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  {
    VlmClient client(e, cache, dir.path() / "work");
    ChatResult ok = client.complete(request());
    ASSERT_TRUE(ok.ok) << ok.error;
    server.script({{FakeReply::kStatus500},
                   {FakeReply::kStatus500},
                   {FakeReply::kStatus500},
                   {FakeReply::kStatus500}});
    ChatResult failed = client.complete(request("another"));
    EXPECT_FALSE(failed.ok);
    EXPECT_EQ(failed.error.find(key), std::string::npos);
  }
  EXPECT_EQ(server.requests()[0].authorization, "Bearer " + key);
  for (const auto& entry : fs::recursive_directory_iterator(dir.path())) {
    if (!entry.is_regular_file()) continue;
    EXPECT_EQ(read_file(entry.path()).find(key), std::string::npos) << entry.path();
  }
  ::unsetenv("RAR_TEST_VLM_KEY");
}

TEST_F(ClientTest, AzureStyle) {
  const std::string key = "azure-key-123456";
  ::setenv("RAR_TEST_AZURE_KEY", key.c_str(), 1);
  server.set_expectations({.api_key = key, .azure = true});
  EndpointOptions e = endpoint();
  e.base_url = server.root_url();
  e.azure = true;
  e.azure_deployment = "gpt4o-prod";
  e.api_key_env = "RAR_TEST_AZURE_KEY";
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(server.requests()[0].path, "/openai/deployments/gpt4o-prod/chat/completions");
  EXPECT_FALSE(server.requests()[0].body.contains("model"));
  ::unsetenv("RAR_TEST_AZURE_KEY");
}

TEST_F(ClientTest, ConcurrencyIsBounded) {
  EndpointOptions e = endpoint();
  e.concurrency = 2;
  server.set_delay(0.5);
  VlmClient client(e, {}, dir.path() / "work");
  // The images are encoded once here, so that the six calls only send: two of them then
  // overlap at the server for most of its 0.5 s delay, however slowly the threads start.
  client.request_hash(request("q"));
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 6; ++i)
    threads.emplace_back([&, i] { ok += client.complete(request("q" + std::to_string(i))).ok; });
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok, 6);
  EXPECT_EQ(server.max_in_flight(), 2);
}

// --concurrency auto under the fake server's 429 storms: every request ends answered, and
// the limiter's report says what happened (cuts on 429 or Retry-After, waits on the
// server's x-ratelimit budget).
struct StormCase {
  const char* name;
  test::FakeRateLimit limit;
  const char* cut_reason;  // the history's reason for a cut; "" when none is expected
  const char* waited_for;  // a limit requests must have waited for
};
void PrintTo(const StormCase& c, std::ostream* os) { *os << c.name; }

class StormTest : public ClientTest, public ::testing::WithParamInterface<StormCase> {};

TEST_P(StormTest, AdaptiveConcurrencyFinishesAndReportsIt) {
  const StormCase& c = GetParam();
  EndpointOptions e = endpoint();
  e.adaptive = true;
  e.concurrency = 8, e.concurrency_min = 1, e.concurrency_max = 16;
  e.max_retries = 30;
  e.backoff_max_s = 0.2;
  server.set_rate_limit(c.limit);
  server.set_delay(0.2);
  VlmClient client(e, {}, dir.path() / "work");
  client.request_hash(request("q"));  // the images encoded once, before the threads
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 16; ++i)
    threads.emplace_back([&, i] {
      for (int j = 0; j < 2; ++j)
        ok += client.complete(request("q" + std::to_string(i) + "-" + std::to_string(j))).ok;
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok, 32);
  const RateReport r = client.rate_report();
  EXPECT_TRUE(r.adaptive);
  EXPECT_EQ(r.answers, 32);
  EXPECT_EQ(r.status_429, server.status_429_count());
  EXPECT_EQ(r.retry_afters, c.limit.retry_after ? r.status_429 : 0);
  ASSERT_FALSE(r.history.empty());
  EXPECT_EQ(r.history.front().why, "start");
  EXPECT_EQ(r.history.front().concurrency, 8);
  if (*c.cut_reason) {
    ASSERT_GT(r.status_429, 0);
    EXPECT_GE(r.cuts, 1);
    EXPECT_LT(r.lowest, 8);
    bool cut = false;
    for (const RateChange& h : r.history) cut |= h.why == c.cut_reason;
    EXPECT_TRUE(cut) << r.to_json().dump();
  }
  EXPECT_GT(r.wait_s.count(c.waited_for) ? r.wait_s.at(c.waited_for) : 0.0, 0.0)
      << r.to_json().dump();
  EXPECT_NE(r.text().find("the limit that bound the run"), std::string::npos) << r.text();
}

INSTANTIATE_TEST_SUITE_P(
    Storms, StormTest,
    ::testing::Values(StormCase{"concurrency_with_retry_after",
                                {.max_in_flight = 3, .retry_after = true, .retry_after_s = 0.1},
                                "retry-after",
                                "retry-after"},
                      StormCase{"concurrency_without_retry_after",
                                {.max_in_flight = 3, .retry_after = false},
                                "429",
                                "concurrency"},
                      StormCase{"ratelimit_headers",
                                {.retry_after = false, .window_requests = 6, .window_s = 0.5},
                                "",
                                "x-ratelimit-requests"}),
    [](const auto& info) { return std::string(info.param.name); });

TEST_F(ClientTest, CancelStopsInFlightAndWaitingCalls) {
  server.set_delay(60);  // the server's wait ends when it stops, at the end of the test
  VlmClient client(endpoint(), {}, dir.path() / "work");
  std::thread canceller([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    client.cancel();
  });
  ChatResult r = client.complete(request());
  canceller.join();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.error, "cancelled");
  EXPECT_LT(r.elapsed_s, 30);                   // cancelled after 0.2 s; the answer would take 60 s
  EXPECT_FALSE(client.complete(request()).ok);  // stays cancelled
}

TEST_F(ClientTest, ImagesAreReencodedWithinMaxSide) {
  fs::path big = make_image(dir.path(), "big.png", 3000, 1000);
  ImageOptions io;
  io.max_side = 1000;
  auto [mime, bytes] = encode_image(big, io);
  EXPECT_EQ(mime, "image/jpeg");
  const Image img = decode_image(bytes, "encoded big.png");
  EXPECT_EQ(img.width, 1000);
  EXPECT_EQ(img.height, 333);
  io.format = "png";
  io.max_side = 5000;  // never upscaled
  auto png = encode_image(big, io);
  EXPECT_EQ(png.first, "image/png");
  EXPECT_EQ(decode_image(png.second, "encoded big.png").width, 3000);
  EXPECT_THROW(encode_image(dir.path() / "missing.png", io), std::runtime_error);
  std::ofstream(dir.path() / "junk.png") << "not an image";
  EXPECT_THROW(encode_image(dir.path() / "junk.png", io), std::runtime_error);
}

TEST(ClientOptions, RejectsUnusableOptions) {
  test::DeadPort dead;
  TempDir work;
  EndpointOptions e;
  EXPECT_THROW(VlmClient(e, {}, work.path()), std::invalid_argument);
  e.base_url = dead.url();
  EXPECT_THROW(VlmClient(e, {}, work.path()), std::invalid_argument);
  e.model = "m";
  e.images.format = "gif";
  EXPECT_THROW(VlmClient(e, {}, work.path()), std::invalid_argument);
}

TEST(ClientNetwork, ConnectionRefusedIsRetriedThenReported) {
  test::DeadPort dead;  // refuses every connection until the test ends
  TempDir work;
  EndpointOptions e;
  e.base_url = dead.url();
  e.model = "m";
  e.api_key_env = "";
  e.max_retries = 1;
  e.backoff_initial_s = 0.01;
  VlmClient client(e, {}, work.path());
  ChatRequest r;
  r.messages.push_back({"user", {{"hello", {}}}});
  ChatResult res = client.complete(r);
  EXPECT_FALSE(res.ok);
  EXPECT_EQ(res.attempts, 2);
  EXPECT_NE(res.error.find("network error"), std::string::npos) << res.error;
}

}  // namespace
}  // namespace rar

namespace rar {
namespace {

// A self-signed certificate for 127.0.0.1, made with the openssl command at test time.
struct TestCertificate {
  TempDir dir;
  fs::path cert = dir.path() / "cert.pem", key = dir.path() / "key.pem";
  TestCertificate() {
    const std::string cmd =
        "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=rar-test "
        "-addext subjectAltName=IP:127.0.0.1 -keyout '" +
        key.string() + "' -out '" + cert.string() + "' 2>/dev/null";
    if (std::system(cmd.c_str()) != 0) throw std::runtime_error("openssl req failed: " + cmd);
  }
};

EndpointOptions tls_endpoint(const FakeVlmServer& server) {
  EndpointOptions e;
  e.base_url = server.base_url();
  e.model = "fake-vlm";
  e.api_key_env = "";
  e.max_retries = 3;
  e.backoff_initial_s = 0.01;
  e.timeout_s = 10;
  return e;
}

ChatRequest hello() {
  ChatRequest r;
  r.messages.push_back({"user", {{"Parts: part_0 part_1", {}}}});
  return r;
}

TEST(ClientTls, VerifiesByDefaultTrustsACaBundleAndWarnsWhenInsecure) {
  TestCertificate c;
  FakeVlmServer server({}, false, {c.cert.string(), c.key.string()});
  ASSERT_EQ(server.base_url().rfind("https://", 0), 0u);
  TempDir work;

  // Verification is on by default: the self-signed certificate is refused, once.
  ChatResult refused = VlmClient(tls_endpoint(server), {}, work.path()).complete(hello());
  EXPECT_FALSE(refused.ok);
  EXPECT_EQ(refused.attempts, 1) << "a certificate failure is not retried";
  EXPECT_NE(refused.error.find("--ca-bundle"), std::string::npos) << refused.error;
  EXPECT_EQ(server.request_count(), 0);

  // Its certificate as the CA bundle: accepted.
  EndpointOptions trusted = tls_endpoint(server);
  trusted.ca_bundle = c.cert.string();
  ChatResult ok = VlmClient(trusted, {}, work.path()).complete(hello());
  EXPECT_TRUE(ok.ok) << ok.error;
  EXPECT_EQ(server.request_count(), 1);

  // --insecure works too, and is never silent (the warning goes to the log).
  EndpointOptions insecure = tls_endpoint(server);
  insecure.insecure = true;
  ::testing::internal::CaptureStderr();
  ::testing::internal::CaptureStdout();
  VlmClient client(insecure, {}, work.path());
  std::string logged = ::testing::internal::GetCapturedStdout();
  logged += ::testing::internal::GetCapturedStderr();
  EXPECT_NE(logged.find("NOT verified"), std::string::npos) << logged;
  EXPECT_TRUE(client.complete(hello()).ok);

  // A CA bundle that does not exist is an option error naming it.
  EndpointOptions missing = tls_endpoint(server);
  missing.ca_bundle = (work.path() / "nope.pem").string();
  try {
    VlmClient bad(missing, {}, work.path());
    FAIL() << "accepted a missing CA bundle";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("nope.pem"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rar

// Served model, cut answers, prompt caching, latency, streaming and the pre-flight check.
namespace rar {
namespace {

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST_F(ClientTest, ServedModelAndFingerprintAreRecordedAndRestoredFromTheCache) {
  server.script({{.kind = FakeReply::kAnswer,
                  .served_model = "fake-vlm-2024-08-06",
                  .system_fingerprint = "fp_44709d6fcb"}});
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  ChatResult first = client.complete(request());
  ASSERT_TRUE(first.ok) << first.error;
  EXPECT_EQ(first.served_model, "fake-vlm-2024-08-06");
  EXPECT_EQ(first.system_fingerprint, "fp_44709d6fcb");
  VlmClient again(endpoint(), cache, dir.path() / "work");
  ChatResult hit = again.complete(request());
  ASSERT_TRUE(hit.cached);
  EXPECT_EQ(hit.served_model, "fake-vlm-2024-08-06");
  EXPECT_EQ(hit.system_fingerprint, "fp_44709d6fcb");
  EXPECT_EQ(server.request_count(), 1);

  // A server that does not say: both empty.
  server.script({{.kind = FakeReply::kAnswer, .served_model = ""}});
  ChatResult silent = client.complete(request("no model field"));
  ASSERT_TRUE(silent.ok) << silent.error;
  EXPECT_EQ(silent.served_model, "");
  EXPECT_EQ(silent.system_fingerprint, "");
}

TEST_F(ClientTest, PriceFollowsTheServedModel) {
  EndpointOptions e = endpoint();
  e.prices["fake-vlm"] = {2.0, 8.0};
  e.prices["fake-vlm-mini"] = {0.5, 1.0};
  e.prices["other-model"] = {3.0, 12.0};
  VlmClient client(e, {}, dir.path() / "work");
  struct Case {
    std::string served;  // what the response's "model" says ("" = absent)
    bool known;
    double input, output;
  };
  const std::vector<Case> cases = {
      {"fake-vlm", true, 2.0, 8.0},             // the model asked for
      {"", true, 2.0, 8.0},                     // the server does not say
      {"fake-vlm-2024-08-06", true, 2.0, 8.0},  // a dated snapshot of it
      {"fake-vlm-mini", true, 0.5, 1.0},        // in the table: its own price
      {"other-model", true, 3.0, 12.0},         // another model, in the table
      {"unknown-model", false, 0, 0},           // another model, not in the table
  };
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    server.script({{.kind = FakeReply::kAnswer, .served_model = c.served}});
    ChatResult r = client.complete(request("pricing " + std::to_string(i)));
    ASSERT_TRUE(r.ok) << r.error;
    EXPECT_EQ(r.served_model, c.served);
    EXPECT_EQ(r.cost_known, c.known) << c.served;
    double want = (r.usage.prompt_tokens * c.input + r.usage.completion_tokens * c.output) / 1e6;
    EXPECT_DOUBLE_EQ(r.cost_usd, c.known ? want : 0.0) << c.served;
  }
}

TEST_F(ClientTest, CachedPromptTokensArePricedAtTheCachedRate) {
  EndpointOptions e = endpoint();
  e.prices["fake-vlm"] = {2.5, 10.0, 1.25};
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(e, cache, dir.path() / "work");
  server.script({{.kind = FakeReply::kAnswer, .cached_tokens = 128}});
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_GT(r.usage.prompt_tokens, 128);
  EXPECT_EQ(r.usage.cached_prompt_tokens, 128);
  const double want =
      ((r.usage.prompt_tokens - 128) * 2.5 + 128 * 1.25 + r.usage.completion_tokens * 10.0) / 1e6;
  EXPECT_DOUBLE_EQ(r.cost_usd, want);
  ChatResult hit = client.complete(request());
  ASSERT_TRUE(hit.cached);
  EXPECT_EQ(hit.usage.cached_prompt_tokens, 128);
  EXPECT_DOUBLE_EQ(hit.cost_usd, want);

  // Without a cached rate they cost the input rate.
  EndpointOptions plain = endpoint();
  plain.prices["fake-vlm"] = {2.5, 10.0};
  VlmClient no_rate(plain, {}, dir.path() / "work");
  server.script({{.kind = FakeReply::kAnswer, .cached_tokens = 128}});
  ChatResult p = no_rate.complete(request());
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.usage.cached_prompt_tokens, 128);
  EXPECT_DOUBLE_EQ(p.cost_usd,
                   (p.usage.prompt_tokens * 2.5 + p.usage.completion_tokens * 10.0) / 1e6);
}

// OpenAI's documented examples of its per-tile rule, and the sizes read from the images as
// they are sent (the estimate's input).
TEST_F(ClientTest, ImageTokensFollowTheTileRuleForTheSizesSent) {
  EXPECT_EQ(image_tokens(1024, 1024, "high"), 765);   // 768 x 768: 4 tiles
  EXPECT_EQ(image_tokens(2048, 4096, "high"), 1105);  // 1024 x 2048, then 768 x 1536: 6 tiles
  EXPECT_EQ(image_tokens(4096, 8192, "low"), 85);
  EXPECT_EQ(image_tokens(300, 200, "auto"), 255);  // never scaled up: 1 tile
  const auto [w, h] = image_dimensions(encode_image(image_b, {}).second);  // JPEG
  EXPECT_EQ(w, 300);
  EXPECT_EQ(h, 900);
  ImageOptions png;
  png.format = "png";
  png.max_side = 450;
  EXPECT_EQ(image_dimensions(encode_image(image_b, png).second), std::make_pair(150, 450));
  EXPECT_EQ(image_dimensions("not an image"), std::make_pair(0, 0));
  VlmClient client(endpoint(), {}, dir.path() / "work");
  const RequestEstimate e = client.estimate(request());
  EXPECT_EQ(e.requests, 1);
  EXPECT_EQ(e.images, 2);
  // a.png 640 x 480 (2 x 1 tiles at 640 x 480) and b.png 300 x 900 (1 x 2 tiles).
  EXPECT_EQ(e.image_tokens, (170 * 2 + 85) + (170 * 2 + 85));
  EXPECT_GT(e.text_tokens, 0);
  EXPECT_EQ(server.request_count(), 0);  // nothing sent
}

// --reasoning-effort: sent, part of the cache key only when set; reasoning tokens recorded
// (from the answer and from the cache) and billed once, inside completion_tokens.
TEST_F(ClientTest, ReasoningEffortIsSentAndReasoningTokensAreRecordedAndBilledOnce) {
  EndpointOptions plain = endpoint();
  VlmClient without(plain, {}, dir.path() / "work");
  const std::string plain_hash = without.request_hash(request());
  EndpointOptions e = endpoint();
  e.reasoning_effort = "high";
  e.prices["fake-vlm"] = {2.5, 10.0};
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(e, cache, dir.path() / "work");
  EXPECT_NE(client.request_hash(request()), plain_hash);
  server.script({{.kind = FakeReply::kAnswer, .reasoning_tokens = 300}});
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_EQ(server.request_count(), 1);
  EXPECT_TRUE(server.requests()[0].valid) << server.requests()[0].problem;
  EXPECT_EQ(server.requests()[0].body.value("reasoning_effort", ""), "high");
  ASSERT_TRUE(without.complete(request()).ok);
  EXPECT_FALSE(server.requests()[1].body.contains("reasoning_effort"));
  EXPECT_EQ(r.usage.reasoning_tokens, 300);
  ASSERT_GT(r.usage.completion_tokens, 300);  // the text's tokens and the 300
  EXPECT_DOUBLE_EQ(r.cost_usd,
                   (r.usage.prompt_tokens * 2.5 + r.usage.completion_tokens * 10.0) / 1e6);
  ChatResult hit = client.complete(request());
  ASSERT_TRUE(hit.cached);
  EXPECT_EQ(hit.usage.reasoning_tokens, 300);
  EXPECT_DOUBLE_EQ(hit.cost_usd, r.cost_usd);

  EndpointOptions bad = endpoint();
  bad.reasoning_effort = "extreme";
  EXPECT_THROW(VlmClient(bad, {}, dir.path() / "work"), std::invalid_argument);
}

TEST_F(ClientTest, ABudgetSpentOnReasoningIsACutEmptyAnswer) {
  EndpointOptions e = endpoint();
  e.reasoning_effort = "medium";
  e.max_tokens_field = "max_completion_tokens";
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(e, cache, dir.path() / "work");
  server.script({{FakeReply::kReasoningLength}});
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_TRUE(r.truncated());
  EXPECT_EQ(r.text, "");
  EXPECT_EQ(r.usage.reasoning_tokens, e.max_tokens);
  EXPECT_EQ(r.usage.completion_tokens, e.max_tokens);
  EXPECT_FALSE(client.complete(request()).cached);  // not kept: asked again
}

TEST_F(ClientTest, LengthCutAnswerIsReturnedButNotCached) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  server.script({{FakeReply::kLength}});
  ChatResult cut = client.complete(request());
  ASSERT_TRUE(cut.ok) << cut.error;
  EXPECT_TRUE(cut.truncated());
  ChatResult again = client.complete(request());  // asks the model again
  ASSERT_TRUE(again.ok) << again.error;
  EXPECT_FALSE(again.cached);
  EXPECT_FALSE(again.truncated());
  EXPECT_EQ(server.request_count(), 2);
  EXPECT_TRUE(client.complete(request()).cached);  // the full answer is kept
  EXPECT_EQ(server.request_count(), 2);
}

TEST_F(ClientTest, CachedCutAnswerOfAnOlderVersionIsNotAHit) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  {
    vlm_detail::ResponseCache old(cache.path);
    old.put(client.request_hash(request()), "fake-vlm",
            R"({"text": "{\"connections\": [", "finish_reason": "length",)"
            R"( "prompt_tokens": 10, "completion_tokens": 4096})");
  }
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_FALSE(r.cached);
  EXPECT_EQ(r.finish_reason, "stop");
  EXPECT_EQ(server.request_count(), 1);
  EXPECT_TRUE(client.complete(request()).cached);  // replaced by the full answer
}

TEST_F(ClientTest, ElapsedIsSetOnEveryPath) {
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  ChatResult ok = client.complete(request());
  ASSERT_TRUE(ok.ok);
  EXPECT_GT(ok.elapsed_s, 0);
  EXPECT_GE(ok.elapsed_s, ok.latency_s);
  ChatResult hit = client.complete(request());
  ASSERT_TRUE(hit.cached);
  EXPECT_GT(hit.elapsed_s, 0);
  EXPECT_EQ(hit.latency_s, 0);
  server.script({{FakeReply::kStatus400}});
  ChatResult error = client.complete(request("refused"));
  ASSERT_FALSE(error.ok);
  EXPECT_GT(error.elapsed_s, 0);
  client.cancel();
  ChatResult cancelled = client.complete(request("cancelled"));
  EXPECT_EQ(cancelled.error, "cancelled");
  EXPECT_GT(cancelled.elapsed_s, 0);
}

TEST_F(ClientTest, TimeoutWithoutStreamSaysSoAndPointsAtStream) {
  EndpointOptions e = endpoint();
  e.timeout_s = 0.4;
  e.max_retries = 0;
  server.script({{FakeReply::kSlow, "", 0, 60}});  // 150 times the timeout
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_FALSE(r.ok);
  EXPECT_TRUE(contains(r.error, "timed out after 0.4 s (--timeout, the whole request)")) << r.error;
  EXPECT_TRUE(contains(r.error, "--stream")) << r.error;
}

EndpointOptions streaming(EndpointOptions e) {
  e.stream = true;
  return e;
}

TEST_F(ClientTest, StreamAssemblesContentUsageAndFinishReason) {
  server.script({{.kind = FakeReply::kAnswer,
                  .served_model = "fake-vlm-2024-08-06",
                  .system_fingerprint = "fp_stream",
                  .cached_tokens = 64}});
  VlmClient client(streaming(endpoint()), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.text,
            FakeVlmServer::default_answer("Parts: part_0 part_1 part_2 part_3\noverview\n"));
  EXPECT_EQ(r.finish_reason, "stop");
  EXPECT_EQ(r.served_model, "fake-vlm-2024-08-06");
  EXPECT_EQ(r.system_fingerprint, "fp_stream");
  EXPECT_EQ(r.usage.cached_prompt_tokens, 64);
  ASSERT_EQ(server.request_count(), 1);
  const nlohmann::json sent = server.requests()[0].body;
  EXPECT_EQ(sent.value("stream", false), true);
  EXPECT_EQ(sent["stream_options"].value("include_usage", false), true);

  // The same usage as the answer without streaming, and the same cache key.
  VlmClient plain(endpoint(), {}, dir.path() / "work");
  ChatResult p = plain.complete(request());
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_EQ(p.text, r.text);
  EXPECT_EQ(p.usage.prompt_tokens, r.usage.prompt_tokens);
  EXPECT_EQ(p.usage.completion_tokens, r.usage.completion_tokens);
  EXPECT_EQ(p.request_hash, r.request_hash);
  EXPECT_FALSE(server.requests()[1].body.contains("stream"));
}

TEST_F(ClientTest, StreamedCutAnswerIsMarkedLengthAndNotCached) {
  server.script({{FakeReply::kLength}});
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(streaming(endpoint()), cache, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.finish_reason, "length");
  EXPECT_FALSE(client.complete(request()).cached);
  EXPECT_EQ(server.request_count(), 2);
}

TEST_F(ClientTest, StreamIdleTimeoutDoesNotCutASteadyStream) {
  EndpointOptions e = streaming(endpoint());
  e.timeout_s = 1;
  e.max_retries = 0;
  // At least 25 chunks (8 bytes each) 0.1 s apart: the answer takes more than twice the
  // timeout in all, but never pauses for a tenth of it.
  std::string text = R"({"connections": [)";
  for (int i = 0; i < 20; ++i) text += (i ? ", [" : "[") + std::to_string(i) + ", 20]";
  text += "]}";
  ASSERT_GE(text.size(), 25u * 8u);
  server.script({{.kind = FakeReply::kAnswer, .text = text, .chunk_interval_s = 0.1}});
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.attempts, 1);
  EXPECT_GT(r.latency_s, 2 * e.timeout_s);
  EXPECT_EQ(r.text, text);
}

TEST_F(ClientTest, StalledStreamFailsWithAnIdleTimeout) {
  // An idle timeout of 2 s: far above any pause of an ordinary answer (the retry below
  // must stream within it, two images, under ASan), 30 times below the stall.
  EndpointOptions e = streaming(endpoint());
  e.timeout_s = 2;
  e.max_retries = 0;
  server.script({{.kind = FakeReply::kAnswer, .stall_after_chunks = 3, .stall_s = 60}});
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_FALSE(r.ok);
  EXPECT_TRUE(contains(r.error, "timed out: no data for 2 s")) << r.error;
  EXPECT_LT(r.elapsed_s, 30);  // the idle timeout, not the end of the 60 s stall

  // Retried like any timeout: the next attempt streams normally.
  e.max_retries = 1;
  server.script({{.kind = FakeReply::kAnswer, .stall_after_chunks = 3, .stall_s = 60}});
  VlmClient retrying(e, {}, dir.path() / "work");
  ChatResult ok = retrying.complete(request());
  ASSERT_TRUE(ok.ok) << ok.error;
  EXPECT_EQ(ok.attempts, 2);
}

TEST_F(ClientTest, ErrorEventInAStreamIsAnApiError) {
  EndpointOptions e = streaming(endpoint());
  e.max_retries = 0;
  server.script({{FakeReply::kStreamError}});
  VlmClient client(e, {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_FALSE(r.ok);
  EXPECT_TRUE(contains(r.error, "API error in the stream (code 500)")) << r.error;
  EXPECT_TRUE(contains(r.error, "while streaming")) << r.error;
}

class StreamFaultTest : public ClientTest, public ::testing::WithParamInterface<FaultCase> {};

TEST_P(StreamFaultTest, RetriedThenOk) {
  server.script({{GetParam().kind, "", 0, 0}});
  VlmClient client(streaming(endpoint()), {}, dir.path() / "work");
  ChatResult r = client.complete(request());
  ASSERT_TRUE(r.ok) << GetParam().name << ": " << r.error;
  EXPECT_EQ(r.attempts, 2) << GetParam().name;
  EXPECT_EQ(r.finish_reason, "stop");
}

INSTANTIATE_TEST_SUITE_P(Faults, StreamFaultTest,
                         ::testing::Values(FaultCase{"429", FakeReply::kStatus429},
                                           FaultCase{"500", FakeReply::kStatus500},
                                           FaultCase{"drop", FakeReply::kDrop},
                                           FaultCase{"truncated", FakeReply::kTruncated},
                                           FaultCase{"html", FakeReply::kHtml},
                                           FaultCase{"empty", FakeReply::kEmptyChoices},
                                           FaultCase{"error_event", FakeReply::kStreamError}),
                         [](const auto& info) { return std::string(info.param.name); });

TEST_F(ClientTest, CancelStopsAStream) {
  server.script({{.kind = FakeReply::kAnswer, .stall_after_chunks = 2, .stall_s = 60}});
  EndpointOptions e = streaming(endpoint());
  e.timeout_s = 30;
  VlmClient client(e, {}, dir.path() / "work");
  std::thread canceller([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    client.cancel();
  });
  ChatResult r = client.complete(request());
  canceller.join();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.error, "cancelled");
  EXPECT_LT(r.elapsed_s, 30);  // cancelled after 0.3 s; the stall lasts 60 s
}

TEST_F(ClientTest, CheckEndpointListsTheModels) {
  VlmClient client(endpoint(), {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  EXPECT_TRUE(c.ok) << c.error;
  EXPECT_EQ(c.how, "GET /models");
  EXPECT_EQ(c.http_status, 200);
  EXPECT_EQ(c.models, std::vector<std::string>{"fake-vlm"});
  EXPECT_EQ(server.models_request_count(), 1);
  EXPECT_EQ(server.request_count(), 0);  // no completion was needed
}

TEST_F(ClientTest, CheckEndpointReportsARejectedKeyWithoutPrintingIt) {
  const std::string key = "sk-wrong-0123456789abcdef";
  ::setenv("RAR_TEST_CHECK_KEY", key.c_str(), 1);
  server.set_expectations({.api_key = std::string("sk-right-key")});
  EndpointOptions e = endpoint();
  e.api_key_env = "RAR_TEST_CHECK_KEY";
  VlmClient client(e, {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  ::unsetenv("RAR_TEST_CHECK_KEY");
  EXPECT_FALSE(c.ok);
  EXPECT_EQ(c.http_status, 401);
  EXPECT_TRUE(contains(c.error, "the server rejected the API key (HTTP 401)")) << c.error;
  EXPECT_TRUE(contains(c.error, "--api-key-env RAR_TEST_CHECK_KEY")) << c.error;
  EXPECT_FALSE(contains(c.error, key)) << c.error;
  EXPECT_EQ(server.request_count(), 0);
}

TEST(ClientCheck, ConnectionRefusedIsReportedAtOnce) {
  test::DeadPort dead;
  EndpointOptions e;
  e.base_url = dead.url();
  e.model = "m";
  e.api_key_env = "";
  e.max_retries = 6;
  // A retry would wait at least 30 s (equal jitter: half the 60 s cap is fixed); a refused
  // connection is reported in milliseconds. The bound of 10 s lies between.
  e.backoff_initial_s = 60;
  e.backoff_max_s = 60;
  TempDir work;
  VlmClient client(e, {}, work.path());
  auto start = std::chrono::steady_clock::now();
  EndpointCheck c = client.check_endpoint();
  double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_FALSE(c.ok);
  EXPECT_TRUE(contains(c.error, "cannot connect to " + e.base_url + "/models")) << c.error;
  EXPECT_TRUE(contains(c.error, "--base-url")) << c.error;
  EXPECT_LT(wall, 10);
  EXPECT_LT(c.seconds, 10);
}

TEST_F(ClientTest, CheckEndpointFallsBackToACompletionWithoutModels) {
  server.set_expectations({.models_endpoint = false});
  CacheOptions cache{dir.path() / "c.sqlite", CacheMode::kUse};
  VlmClient client(endpoint(), cache, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  EXPECT_TRUE(c.ok) << c.error;
  EXPECT_EQ(c.how, "one-token completion");
  EXPECT_EQ(server.models_request_count(), 1);
  ASSERT_EQ(server.request_count(), 1);
  const test::SeenRequest probe = server.requests()[0];
  EXPECT_TRUE(probe.valid) << probe.problem;
  EXPECT_EQ(probe.body["max_tokens"], 1);
  EXPECT_FALSE(probe.body.contains("response_format"));
  EXPECT_EQ(probe.user_text, "Reply with OK.");
  // Never cached: asking the same thing through complete() reaches the server.
  ChatRequest same;
  same.messages.push_back({"user", {{"Reply with OK.", {}}}});
  EXPECT_FALSE(client.complete(same).cached);
  EXPECT_EQ(server.request_count(), 2);
}

TEST_F(ClientTest, CheckEndpointFallsBackWhenModelsIsAWebPage) {
  server.set_expectations(
      {.models_status = 200, .models_body = "<!doctype html><title>llama.cpp</title>"});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  EXPECT_TRUE(c.ok) << c.error;
  EXPECT_EQ(c.how, "one-token completion");
  EXPECT_EQ(server.request_count(), 1);
}

TEST_F(ClientTest, CheckEndpointReportsOtherStatusesWithTheBody) {
  server.set_expectations(
      {.models_status = 503,
       .models_body =
           R"({"error": {"code": 503, "message": "Loading model", "type": "unavailable_error"}})"});
  VlmClient client(endpoint(), {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  EXPECT_FALSE(c.ok);
  EXPECT_EQ(c.http_status, 503);
  EXPECT_TRUE(contains(c.error, "HTTP 503")) << c.error;
  EXPECT_TRUE(contains(c.error, "Loading model")) << c.error;
  EXPECT_EQ(server.request_count(), 0);
}

TEST_F(ClientTest, CheckEndpointFallbackJudgesTheKeyToo) {
  ::setenv("RAR_TEST_CHECK_KEY2", "sk-wrong-key-abcdef", 1);
  server.set_expectations({.api_key = std::string("sk-right-key"), .models_endpoint = false});
  EndpointOptions e = endpoint();
  e.api_key_env = "RAR_TEST_CHECK_KEY2";
  VlmClient client(e, {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  ::unsetenv("RAR_TEST_CHECK_KEY2");
  EXPECT_FALSE(c.ok);
  EXPECT_EQ(c.how, "one-token completion");
  EXPECT_EQ(c.http_status, 401);
  EXPECT_TRUE(contains(c.error, "rejected the API key")) << c.error;
}

TEST_F(ClientTest, CheckEndpointOnAzureGoesStraightToACompletion) {
  server.set_expectations({.azure = true});
  EndpointOptions e = endpoint();
  e.base_url = server.root_url();
  e.azure = true;
  VlmClient client(e, {}, dir.path() / "work");
  EndpointCheck c = client.check_endpoint();
  EXPECT_TRUE(c.ok) << c.error;
  EXPECT_EQ(c.how, "one-token completion");
  EXPECT_EQ(server.models_request_count(), 0);
  EXPECT_EQ(server.request_count(), 1);
}

}  // namespace
}  // namespace rar
