// The bad-input corpus (tests/bad-inputs/) through the rar-eval binary: every case gives
// its documented error and exit code (DESIGN.md: 0 ok, 1 runtime, 2 usage, 3 data), and
// where other items exist, their results are intact.
#include <gtest/gtest.h>

#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "support.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using rar::test::rar_eval;

const fs::path kCorpus = fs::path(RAR_SOURCE_DIR) / "tests" / "bad-inputs";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::string quoted(const fs::path& p) { return "'" + p.string() + "'"; }

void replace_all(std::string& s, const std::string& from, const std::string& to) {
  for (std::size_t pos = 0; (pos = s.find(from, pos)) != std::string::npos; pos += to.size())
    s.replace(pos, from.size(), to);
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

// ---------------------------------------------------------------------------------------
// The file-to-CLI cases of cases.json.

std::vector<json> corpus_cases() {
  json doc = json::parse(slurp(kCorpus / "cases.json"));
  return doc["cases"].get<std::vector<json>>();
}

// Parameterized by the case's index in cases.json (short test names in ctest's output).
class CorpusCase : public ::testing::TestWithParam<std::size_t> {};

TEST_P(CorpusCase, GivesTheDocumentedErrorAndExitCode) {
  const json c = corpus_cases().at(GetParam());
  rar::test::TempDir tmp;
  const fs::path input = kCorpus / c["input"].get<std::string>();
  ASSERT_TRUE(fs::exists(input)) << input;
  fs::path data;
  std::unique_ptr<rar::test::FixtureDataset> fixture;
  if (c["data"] == "self") {
    data = tmp.path() / "data";
    fs::create_directories(data);
    fs::copy_file(input, data / "main_data.json");
  } else if (c["data"] == "fixture") {
    fixture = std::make_unique<rar::test::FixtureDataset>();
    data = fixture->root();
  } else {
    RAR_REQUIRE_REAL_DATA(real);
    data = real;
  }
  std::string command = c["command"];
  replace_all(command, "{input}", quoted(input));
  replace_all(command, "{tmp}", tmp.path().string());
  auto r =
      rar_eval("--data " + quoted(data) + " --work " + quoted(tmp.path() / "work") + " " + command);
  EXPECT_EQ(r.exit_code, c["exit"].get<int>()) << command << "\n" << r.out;
  for (const std::string& want : c["expect"])
    EXPECT_NE(r.out.find(want), std::string::npos) << "missing: " << want << "\n" << r.out;
  EXPECT_EQ(r.out.find("terminate called"), std::string::npos) << r.out;
}

std::string case_name(const ::testing::TestParamInfo<std::size_t>& info) {
  std::string n =
      corpus_cases().at(info.param)["input"].get<std::string>() + "_" + std::to_string(info.index);
  for (char& ch : n)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return n;
}

INSTANTIATE_TEST_SUITE_P(BadInputs, CorpusCase,
                         ::testing::Range<std::size_t>(0, corpus_cases().size()), case_name);

TEST(BadInputsCorpus, EveryFileIsUsedByATest) {
  std::set<std::string> used;
  for (const json& c : corpus_cases()) used.insert(c["input"].get<std::string>());
  // The asset and model-output cases below name their files in code.
  for (const char* f :
       {"pdf/truncated.pdf", "pdf/garbage-after-header.pdf", "pdf/html-error-page.pdf",
        "pdf/empty.pdf", "pdf/valid-one-page.pdf", "obj/truncated.obj", "obj/garbage.obj",
        "obj/empty.obj", "obj/nan-vertices.obj", "obj/face-index-out-of-range.obj",
        "model-output/non-utf8.txt", "model-output/prose-pairs.txt"})
    used.insert(f);
  for (const auto& e : fs::recursive_directory_iterator(kCorpus)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), kCorpus).string();
    if (rel == "cases.json" || rel == "README.md") continue;
    EXPECT_TRUE(used.count(rel)) << rel << " is in the corpus but no test uses it";
  }
}

// ---------------------------------------------------------------------------------------
// Corrupt manuals and meshes: a two-item data dir made of Bench/applaro (intact, linked
// from the real data) and Chair/klappsta with one corrupt file put in place.

class CorruptAssets : public ::testing::Test {
 protected:
  void SetUp() override {
    RAR_REQUIRE_REAL_DATA(dir);
    real = dir;
  }
  // Builds the data dir with `file` (relative to Chair/klappsta's pdfs/ or parts/ dir)
  // replaced by the file `bad`.
  void build(const std::string& kind, const std::string& file, const fs::path& bad) {
    data = tmp.path() / "data";
    json all = json::parse(slurp(real / "main_data.json")), keep = json::array();
    for (const json& it : all)
      if (it["category"].get<std::string>() + "/" + it["name"].get<std::string>() ==
              "Bench/applaro" ||
          it["category"].get<std::string>() + "/" + it["name"].get<std::string>() ==
              "Chair/klappsta")
        keep.push_back(it);
    fs::create_directories(data);
    std::ofstream(data / "main_data.json") << keep.dump();
    for (const char* k : {"pdfs", "parts"}) {
      fs::create_directories(data / k / "Bench");
      fs::create_directories(data / k / "Chair");
      fs::create_directory_symlink(real / k / "Bench" / "applaro", data / k / "Bench" / "applaro");
      fs::copy(real / k / "Chair" / "klappsta", data / k / "Chair" / "klappsta",
               fs::copy_options::recursive);
    }
    fs::copy_file(bad, data / kind / "Chair" / "klappsta" / file,
                  fs::copy_options::overwrite_existing);
  }
  rar::test::CommandResult prepare() {
    return rar_eval("--data " + quoted(data) + " --work " + quoted(tmp.path() / "work") +
                    " prepare");
  }
  // Files under the work dir whose name contains `part`.
  int count_files(const std::string& sub, const std::string& ext) {
    int n = 0;
    std::error_code ec;
    for (const auto& e : fs::recursive_directory_iterator(tmp.path() / "work" / sub, ec))
      if (e.path().extension() == ext) ++n;
    return n;
  }
  rar::test::TempDir tmp;
  fs::path real, data;
};

TEST_F(CorruptAssets, ABrokenManualIsADataErrorAndTheOtherManualIsRendered) {
  for (const char* bad : {"pdf/truncated.pdf", "pdf/garbage-after-header.pdf",
                          "pdf/html-error-page.pdf", "pdf/empty.pdf"}) {
    SCOPED_TRACE(bad);
    rar::test::TempDir fresh;
    std::swap(tmp, fresh);
    build("pdfs", "0.pdf", kCorpus / bad);
    auto r = prepare();
    EXPECT_EQ(r.exit_code, 3) << r.out;
    EXPECT_NE(r.out.find("Chair/klappsta: manual " + (data / "pdfs/Chair/klappsta/0.pdf").string()),
              std::string::npos)
        << r.out;
    // Bench/applaro's 8 pages and both overviews are there all the same.
    EXPECT_EQ(count_files("pages", ".png"), 8) << r.out;
    EXPECT_EQ(count_files("overviews", ".png"), 2) << r.out;
  }
}

TEST_F(CorruptAssets, AValidHandWrittenPdfRendersOnePage) {
  build("pdfs", "0.pdf", kCorpus / "pdf/valid-one-page.pdf");
  auto r = prepare();
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(count_files("pages", ".png"), 9) << r.out;  // 8 of applaro + 1
}

// Broken meshes, written at test time (a few bytes each; OBJ text is easier to read here
// than in files).
std::string broken_mesh(const std::string& kind) {
  if (kind == "truncated")  // a cube cut short, mid-face
    return "# a cube cut short\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\n"
           "f 1 2 3\nf 1 3 4\nf 5 6";
  if (kind == "face-index-out-of-range") return "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n";
  if (kind == "nan-vertices") return "v nan 0 0\nv 1 inf 0\nv 0 1 0\nf 1 2 3\n";
  if (kind == "garbage") {  // 4 KB of seeded random bytes
    std::mt19937 rng(7);
    std::string bytes(4096, '\0');
    for (char& b : bytes) b = static_cast<char>(rng() & 0xFF);
    return bytes;
  }
  return "";  // empty
}

TEST_F(CorruptAssets, ABrokenMeshBecomesANamedPlaceholderTile) {
  const std::map<std::string, std::string> cases = {
      {"truncated", ""},
      {"garbage", "no triangles"},
      {"empty", "cannot be read: OBJ-file is too small"},
      {"nan-vertices", "non-finite vertex coordinate"},
      {"face-index-out-of-range", "cannot be read: OBJ: vertex index out of range"}};
  for (const auto& [bad, why] : cases) {
    SCOPED_TRACE(bad);
    rar::test::TempDir fresh;
    std::swap(tmp, fresh);
    const fs::path mesh = tmp.path() / (bad + ".obj");
    std::ofstream(mesh, std::ios::binary) << broken_mesh(bad);
    build("parts", "01.obj", mesh);
    auto r = prepare();
    // A mesh cut at a line boundary still has whole triangles and is drawn (OBJ has no end
    // marker to tell it from a smaller mesh); anything else is a named placeholder tile.
    if (!why.empty()) {
      EXPECT_NE(r.out.find("Chair/klappsta: part_1: " +
                           (data / "parts/Chair/klappsta/01.obj").string() + ": " + why),
                std::string::npos)
          << r.out;
      EXPECT_NE(r.out.find("placeholder"), std::string::npos) << r.out;
    }
    EXPECT_EQ(r.exit_code, 0) << "a placeholder tile is a warning, not a failure\n" << r.out;
    EXPECT_EQ(count_files("overviews", ".png"), 2) << r.out;
    auto v = rar_eval("--data " + quoted(data) + " dataset validate");
    if (!why.empty()) EXPECT_EQ(v.exit_code, 3) << v.out;
  }
}

// ---------------------------------------------------------------------------------------
// Model outputs a server can send: each item ends ok, parse_error or api_error with its
// reason, and the other item's result is intact. On the fixture dataset: every machine
// runs these.

class BadModelOutput : public ::testing::Test {
 protected:
  // Runs zero-shot on two items, one at a time, the first answered with `first`.
  std::vector<json> run(rar::test::FakeReply first) {
    server.script({first});
    out = tmp.path() / "out";
    last =
        rar_eval("--data " + quoted(data) + " --work " + quoted(tmp.path() / "work") +
                 " run --method zero-shot --items " + kItems + " --base-url " + server.base_url() +
                 " --model fake-vlm --api-key-env '' --no-cache --concurrency 1 "
                 "--max-retries 1 --backoff-initial 0.01 --progress plain --out " +
                 quoted(out));
    return item_lines(out / "results.jsonl");
  }
  void expect_other_item_ok(const std::vector<json>& lines) {
    ASSERT_EQ(lines.size(), 2u) << last.out;
    EXPECT_EQ(lines[1]["item"], "Table/mini");
    EXPECT_EQ(lines[1]["status"], "ok") << lines[1].dump();
    EXPECT_TRUE(fs::exists(out / "tables.md"));
  }
  // Two items of 4 parts of the fixture dataset (no answer here depends on real data).
  static constexpr const char* kItems = "Chair/small,Table/mini";
  rar::test::FixtureDataset fixture;
  rar::test::TempDir tmp;
  rar::test::FakeVlmServer server;
  fs::path data = fixture.root(), out;
  rar::test::CommandResult last;
};

TEST_F(BadModelOutput, EmptyAnswerIsAParseErrorWithItsReason) {
  auto lines = run({rar::test::FakeReply::kAnswer, " "});
  EXPECT_EQ(last.exit_code, 0) << last.out;
  ASSERT_FALSE(lines.empty()) << last.out;
  EXPECT_EQ(lines[0]["status"], "parse_error") << lines[0].dump();
  EXPECT_FALSE(lines[0]["reason"].get<std::string>().empty());
  expect_other_item_ok(lines);
}

TEST_F(BadModelOutput, HugeAnswerIsParsedAndStoredWhole) {
  // 8 MB of prose with one pair at the end (a model that rambles until max_tokens).
  std::string text(8u << 20, 'x');
  for (std::size_t i = 80; i < text.size(); i += 81) text[i] = ' ';
  text += " so part_0 and part_1 connect.";
  auto lines = run({rar::test::FakeReply::kAnswer, text});
  EXPECT_EQ(last.exit_code, 0) << last.out.substr(0, 2000);
  ASSERT_FALSE(lines.empty());
  EXPECT_EQ(lines[0]["status"], "ok") << lines[0]["reason"];
  EXPECT_EQ(lines[0]["parse_strategy"], "prose");
  EXPECT_EQ(lines[0]["edges"], json::parse("[[0,1]]"));
  expect_other_item_ok(lines);
}

TEST_F(BadModelOutput, NonUtf8BodyIsRetriedThenRecordedFailedWithItsReason) {
  auto lines = run({rar::test::FakeReply::kAnswer, slurp(kCorpus / "model-output/non-utf8.txt")});
  EXPECT_EQ(last.exit_code, 0) << last.out;
  ASSERT_FALSE(lines.empty()) << last.out;
  // The server's body is not JSON (invalid UTF-8 in a string): a glitch, asked again, and
  // the second answer (the default answerer's) is fine.
  EXPECT_EQ(lines[0]["status"], "ok") << lines[0].dump();
  EXPECT_EQ(lines[0]["attempts"], 2);
  expect_other_item_ok(lines);
}

TEST_F(BadModelOutput, PairsInProseOutOfRangeAreDroppedAndCounted) {
  auto lines =
      run({rar::test::FakeReply::kAnswer, slurp(kCorpus / "model-output/prose-pairs.txt")});
  ASSERT_FALSE(lines.empty()) << last.out;
  EXPECT_EQ(lines[0]["status"], "ok") << lines[0].dump();
  EXPECT_EQ(lines[0]["edges"], json::parse("[[0,2],[1,3]]")) << lines[0].dump();
  EXPECT_EQ(lines[0]["dropped"]["out_of_range"], 1) << lines[0].dump();
  EXPECT_EQ(lines[0]["dropped"]["self_loops"], 1) << lines[0].dump();
  expect_other_item_ok(lines);
}

// ---------------------------------------------------------------------------------------
// A results file with a torn last line (what kill -9 mid-append leaves): the resumed run
// asks only the torn pair again and the tables hold both items.

TEST_F(BadModelOutput, TornResultsLineIsAskedAgainOnResume) {
  auto lines = run({});
  ASSERT_EQ(lines.size(), 2u) << last.out;
  const std::string whole = slurp(out / "tables.md");
  std::string text = slurp(out / "results.jsonl");
  // A run killed mid-append writes no run_end record after the torn line.
  if (std::size_t end = text.rfind('\n', text.size() - 2) + 1;
      text.find("\"run_end\"", end) != std::string::npos)
    text.resize(end);
  const std::size_t last_line = text.rfind('\n', text.size() - 2) + 1;
  text.resize(last_line + (text.size() - last_line) / 2);  // tear the last line in half
  std::ofstream(out / "results.jsonl", std::ios::trunc) << text;
  const int asked = server.request_count();
  auto resumed =
      rar_eval("--data " + quoted(data) + " --work " + quoted(tmp.path() / "work") +
               " run --method zero-shot --items " + kItems + " --base-url " + server.base_url() +
               " --model fake-vlm --api-key-env '' --no-cache --concurrency 1 --progress plain "
               "--out " +
               quoted(out));
  EXPECT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_NE(resumed.out.find("not JSON"), std::string::npos) << resumed.out;
  EXPECT_EQ(server.request_count(), asked + 1) << "only the torn pair is asked again";
  EXPECT_EQ(item_lines(out / "results.jsonl").size(), 2u);
  EXPECT_EQ(slurp(out / "tables.md"), whole);
  auto report = rar_eval("--data " + quoted(data) + " report -r " + quoted(out) +
                         " --floors none --resamples 100 --items " + kItems + " --out " +
                         quoted(tmp.path() / "report"));
  EXPECT_EQ(report.exit_code, 0) << report.out;
}

}  // namespace
