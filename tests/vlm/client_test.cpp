// VlmClient against the fake server over real HTTP on 127.0.0.1: answers, every scripted
// fault, the cache, credentials, limits and cancellation.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "fake_vlm_server.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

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

// A synthetic picture: a gradient with a rectangle, w x h.
fs::path make_image(const fs::path& dir, const std::string& name, int w, int h) {
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      img.at<cv::Vec3b>(y, x) =
          cv::Vec3b(static_cast<uchar>(x * 255 / w), static_cast<uchar>(y * 255 / h), 128);
  cv::rectangle(img, cv::Rect(w / 4, h / 4, w / 2, h / 2), cv::Scalar(0, 0, 255), -1);
  fs::path p = dir / name;
  cv::imwrite(p.string(), img);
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
  EndpointOptions e = endpoint();
  e.timeout_s = 0.4;
  server.script({{FakeReply::kSlow, "", 0, 1.5}});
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

TEST_F(ClientTest, RequestHashCoversParametersTextAndImageBytes) {
  VlmClient client(endpoint(), {}, dir.path() / "work");
  std::string h = client.request_hash(request());
  EXPECT_EQ(h, client.request_hash(request()));
  EXPECT_NE(h, client.request_hash(request("other text")));
  EndpointOptions e = endpoint();
  e.max_tokens = 1000;
  VlmClient other(e, {}, dir.path() / "work");
  EXPECT_NE(h, other.request_hash(request()));
  // Same path, new pixels: a new hash (the file identity changes with its mtime and size).
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  make_image(dir.path(), "a.png", 641, 480);
  VlmClient fresh(endpoint(), {}, dir.path() / "work");
  EXPECT_NE(h, fresh.request_hash(request()));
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
  server.set_delay(0.2);
  VlmClient client(e, {}, dir.path() / "work");
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 6; ++i)
    threads.emplace_back([&, i] { ok += client.complete(request("q" + std::to_string(i))).ok; });
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok, 6);
  EXPECT_EQ(server.max_in_flight(), 2);
}

TEST_F(ClientTest, CancelStopsInFlightAndWaitingCalls) {
  server.set_delay(5);
  VlmClient client(endpoint(), {}, dir.path() / "work");
  std::thread canceller([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    client.cancel();
  });
  ChatResult r = client.complete(request());
  canceller.join();
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.error, "cancelled");
  EXPECT_LT(r.elapsed_s, 4.0);
  EXPECT_FALSE(client.complete(request()).ok);  // stays cancelled
}

TEST_F(ClientTest, ImagesAreReencodedWithinMaxSide) {
  fs::path big = make_image(dir.path(), "big.png", 3000, 1000);
  ImageOptions io;
  io.max_side = 1000;
  auto [mime, bytes] = encode_image(big, io);
  EXPECT_EQ(mime, "image/jpeg");
  cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, bytes.data());
  cv::Mat img = cv::imdecode(raw, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 1000);
  EXPECT_EQ(img.rows, 333);
  io.format = "png";
  io.max_side = 5000;  // never upscaled
  auto png = encode_image(big, io);
  EXPECT_EQ(png.first, "image/png");
  cv::Mat raw2(1, static_cast<int>(png.second.size()), CV_8UC1, png.second.data());
  EXPECT_EQ(cv::imdecode(raw2, cv::IMREAD_COLOR).cols, 3000);
  EXPECT_THROW(encode_image(dir.path() / "missing.png", io), std::runtime_error);
  std::ofstream(dir.path() / "junk.png") << "not an image";
  EXPECT_THROW(encode_image(dir.path() / "junk.png", io), std::runtime_error);
}

TEST(ClientOptions, RejectsUnusableOptions) {
  EndpointOptions e;
  EXPECT_THROW(VlmClient(e, {}, "w"), std::invalid_argument);
  e.base_url = "http://127.0.0.1:1/v1";
  EXPECT_THROW(VlmClient(e, {}, "w"), std::invalid_argument);
  e.model = "m";
  e.images.format = "gif";
  EXPECT_THROW(VlmClient(e, {}, "w"), std::invalid_argument);
}

TEST(ClientNetwork, ConnectionRefusedIsRetriedThenReported) {
  EndpointOptions e;
  e.base_url = "http://127.0.0.1:1/v1";  // nothing listens on port 1
  e.model = "m";
  e.api_key_env = "";
  e.max_retries = 1;
  e.backoff_initial_s = 0.01;
  VlmClient client(e, {}, fs::temp_directory_path() / "rar-vlm-test-unused");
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
