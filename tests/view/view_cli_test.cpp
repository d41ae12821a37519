// rar-eval view end to end on the fixture dataset: `prepare` writes the work dir's index,
// `run` the offline predictors' results, a VLM-like results dir refers to the prepared
// images; the site has every page of the contract, and every relative href/src it holds
// names a file that exists.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "rar/image.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using rar::test::rar_eval;
using rar::test::TempDir;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

// Every href="..." and src="..." of a page.
std::vector<std::string> links(const std::string& html) {
  std::vector<std::string> out;
  static const std::regex re(R"re((?:href|src)="([^"]*)")re");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), re); it != std::sregex_iterator();
       ++it)
    out.push_back((*it)[1]);
  return out;
}

std::string unescape_attr(std::string s) {
  for (const auto& [e, c] : std::vector<std::pair<std::string, std::string>>{
           {"&lt;", "<"}, {"&gt;", ">"}, {"&quot;", "\""}, {"&apos;", "'"}, {"&amp;", "&"}}) {
    for (std::size_t at; (at = s.find(e)) != std::string::npos;) s.replace(at, e.size(), c);
  }
  return s;
}

}  // namespace

TEST(ViewCli, SiteOfFixtureResultsHasEveryPageAndNoDeadLink) {
  rar::test::FixtureDataset fx;
  TempDir dir;
  const fs::path work = dir.path() / "work", out = dir.path() / "site";
  const std::string global = "--data " + q(fx.root()) + " --work " + q(work) + " -q ";
  auto p = rar_eval(global + "prepare");
  ASSERT_EQ(p.exit_code, 0) << p.out;
  ASSERT_TRUE(fs::exists(work / "index.json"));
  const json index = json::parse(slurp(work / "index.json"));
  ASSERT_EQ(index["items"].size(), rar::test::FixtureDataset::items().size()) << index.dump(1);

  auto r = rar_eval(global + "run --no-prepare --method complete,chain --out " +
                    q(dir.path() / "offline"));
  ASSERT_EQ(r.exit_code, 0) << r.out;

  // A VLM-like run whose prompts name the prepared overview and pages.
  std::string lines =
      json{{"type", "run"}, {"version", 1}, {"started_at", "2030-01-01T00:00:00Z"}}.dump() + "\n";
  bool with_hits = true;  // alternate lines record retrieval scores; the rest are old lines
  for (const auto& [id, e] : index["items"].items()) {
    json content = json::array({json{{"text", "Parts:"}},
                                json{{"image", (work / e["overview"].get<std::string>()).string()}},
                                json{{"text", "Manual:"}}});
    for (const auto& page : e["pages"])
      content.push_back({{"image", (work / page.get<std::string>()).string()}});
    json l{{"type", "item"},
           {"version", 1},
           {"config", "full-manual"},
           {"method", "full-manual"},
           {"item", id},
           {"status", "ok"},
           {"reason", ""},
           {"edges", json::array({json::array({0, 1})})},
           {"raw_text", "<script>alert(1)</script> [[0, 1]]"},
           {"parse_strategy", "prose"},
           {"served_model", "fake"},
           {"retrieved", json::array({id})},
           {"prompt", json::array({json{{"role", "user"}, {"content", content}}})}};
    if (with_hits)
      l["retrieval_hits"] = json::array(
          {json{{"item", id}, {"score", 12.34}, {"distance", nullptr}, {"retriever", "bm25"}}});
    with_hits = !with_hits;
    lines += l.dump() + "\n";
  }
  // Two invocations that recorded their ends (a run and its resume): 60 s + 30 s.
  lines += json{{"type", "run_end"}, {"version", 1}, {"wall_s", 60.0}}.dump() + "\n" +
           json{{"type", "run"}, {"version", 1}, {"started_at", "2030-01-01T01:00:00Z"}}.dump() +
           "\n" + json{{"type", "run_end"}, {"version", 1}, {"wall_s", 30.0}}.dump() + "\n";
  rar::test::write_text(dir.path() / "vlm/results.jsonl", lines);

  // A second run of the same configs, to compare runs.
  fs::copy(dir.path() / "offline", dir.path() / "rerun", fs::copy_options::recursive);
  auto v = rar_eval(global + "view " + q(dir.path() / "offline") + " " + q(dir.path() / "vlm") +
                    " " + q(dir.path() / "rerun") + " --resamples 50 --out " + q(out));
  ASSERT_EQ(v.exit_code, 0) << v.out;

  // The index: both runs, newest first, linking to their pages.
  const std::string home = slurp(out / "index.html");
  EXPECT_NE(home.find("<table id=\"runs\">"), std::string::npos);
  EXPECT_LT(home.find("data-run=\"vlm\""), home.find("data-run=\"offline\"")) << "newest first";
  EXPECT_NE(home.find("class=\"run-link\" href=\"runs/vlm/index.html\""), std::string::npos);
  // Wall time: the sum of the run segments' records, labelled; a single real run's own.
  EXPECT_NE(home.find("class=\"wall\">1.5 min (sum of 2 run segments)</td>"), std::string::npos)
      << home;
  EXPECT_EQ(home.find("sum over requests"), std::string::npos) << "every run recorded its end";

  const std::string run = slurp(out / "runs/vlm/index.html");
  for (const char* id : {"filter-text", "filter-category", "filter-status", "filter-bucket",
                         "filter-parse", "filter-f1-max", "shown-count"})
    EXPECT_NE(run.find(std::string("id=\"") + id + "\""), std::string::npos) << id;
  EXPECT_NE(run.find("<th data-sort=\"f1\""), std::string::npos);
  EXPECT_NE(run.find("class=\"compare-link\""), std::string::npos);
  EXPECT_EQ(std::count(run.begin(), run.end(), '\n') > 0, true);
  std::size_t rows = 0;
  for (std::size_t at = run.find("<tr class=\"item\""); at != std::string::npos;
       at = run.find("<tr class=\"item\"", at + 1))
    ++rows;
  EXPECT_EQ(rows, rar::test::FixtureDataset::items().size());

  // An item page of the VLM-like run: overview, graph, answer as text, thumbnails.
  std::size_t item_pages = 0, compare_pages = 0, checked = 0, vlm_scored = 0, vlm_unscored = 0;
  for (const auto& e : fs::recursive_directory_iterator(out)) {
    if (e.path().extension() != ".html") continue;
    const std::string html = slurp(e.path());
    SCOPED_TRACE(e.path().string());
    if (e.path().parent_path().filename() == "items") {
      ++item_pages;
      EXPECT_NE(html.find("<svg id=\"graph\""), std::string::npos);
      EXPECT_NE(html.find("<pre id=\"raw-answer\">"), std::string::npos);
      EXPECT_NE(html.find("<pre id=\"prompt\">"), std::string::npos);
      EXPECT_NE(html.find("<section id=\"retrieved\">"), std::string::npos);
      EXPECT_NE(html.find("<img id=\"overview\""), std::string::npos) << "prepared overview";
      if (e.path().string().find("/runs/vlm/") != std::string::npos) {
        EXPECT_NE(html.find("class=\"thumb\""), std::string::npos);
        const bool scored =
            html.find("<span class=\"score\">BM25 12.3</span>") != std::string::npos;
        const bool old =
            html.find("<span class=\"score\">score not recorded</span>") != std::string::npos;
        EXPECT_NE(scored, old) << "a score or 'score not recorded' under every thumbnail";
        (scored ? vlm_scored : vlm_unscored)++;
        EXPECT_NE(html.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
        EXPECT_NE(html.find("class=\"edge tp\""), std::string::npos);
      }
    }
    if (e.path().parent_path().filename() == "compare") {
      ++compare_pages;
      EXPECT_NE(html.find("<table id=\"comparison\">"), std::string::npos);
    }
    EXPECT_EQ(html.find("<script>alert"), std::string::npos);
    EXPECT_EQ(html.find("http://"), std::string::npos);
    EXPECT_EQ(html.find("https://"), std::string::npos);
    for (const std::string& raw : links(html)) {
      const std::string l = unescape_attr(raw);
      EXPECT_FALSE(l.empty());
      EXPECT_NE(l.front(), '/') << "absolute path " << l;
      EXPECT_EQ(l.find("file:"), std::string::npos) << l;
      if (l.front() == '#') continue;
      const std::string path = l.substr(0, l.find('#'));
      EXPECT_TRUE(fs::exists(e.path().parent_path() / path)) << "dead link " << l;
      ++checked;
    }
  }
  EXPECT_EQ(item_pages, 5 * rar::test::FixtureDataset::items().size());
  EXPECT_GT(vlm_scored, 0u);
  EXPECT_GT(vlm_unscored, 0u);
  // The same config in two runs: a row of the paired table and its comparison page.
  const std::string offline_page = slurp(out / "runs/offline/index.html");
  EXPECT_NE(offline_page.find("href=\"compare/chain--vs-run--rerun.html\""), std::string::npos);
  EXPECT_GT(compare_pages, 0u);
  EXPECT_GT(checked, 50u);

  // A second build finds every thumbnail in the work dir's cache.
  auto again = rar_eval("--data " + q(fx.root()) + " --work " + q(work) + " view " +
                        q(dir.path() / "vlm") + " --resamples 50 --out " + q(out));
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_NE(again.out.find("(0 made"), std::string::npos) << again.out;
}

TEST(ViewCli, ReportHtmlWritesTheSiteBesideTheReport) {
  rar::test::FixtureDataset fx;
  TempDir dir;
  const std::string global =
      "--data " + q(fx.root()) + " --work " + q(dir.path() / "work") + " -q ";
  auto r = rar_eval(global + "run --no-prepare --method chain --out " + q(dir.path() / "res"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  // A plain predictions file beside it is in the report, not in the site.
  rar::test::write_text(dir.path() / "mine.jsonl",
                        "{\"item\": \"Chair/tiny\", \"connections\": [[0, 1]]}\n");
  auto rep = rar_eval("--data " + q(fx.root()) + " --work " + q(dir.path() / "work") +
                      " report --resamples 50 --html -r " + q(dir.path() / "res") + " -r " +
                      q(dir.path() / "mine.jsonl") + " --out " + q(dir.path() / "rep"));
  ASSERT_EQ(rep.exit_code, 0) << rep.out;
  EXPECT_NE(rep.out.find("is a predictions file"), std::string::npos) << rep.out;
  EXPECT_TRUE(fs::exists(dir.path() / "rep/report.md"));
  EXPECT_TRUE(fs::exists(dir.path() / "rep/site/index.html"));
  EXPECT_TRUE(fs::exists(dir.path() / "rep/site/runs/res/index.html"));
  EXPECT_FALSE(fs::exists(dir.path() / "rep/site/runs/mine"));
}

TEST(ViewCli, NoResultsIsAUsageErrorAndEmptyResultsADataError) {
  rar::test::FixtureDataset fx;
  TempDir dir;
  EXPECT_EQ(rar_eval("--data " + q(fx.root()) + " view --out " + q(dir.path() / "s")).exit_code, 2);
  rar::test::write_text(dir.path() / "empty/results.jsonl", "");
  EXPECT_EQ(rar_eval("--data " + q(fx.root()) + " view " + q(dir.path() / "empty") + " --out " +
                     q(dir.path() / "s"))
                .exit_code,
            3);
}

// A real `rar-eval run` of full-manual against the fake server records the prompt as sent,
// and the item page shows it: the overview from the prompt, the manual pages as thumbnails
// (captioned with their item and page, from the work dir's index, which the run wrote),
// the image positions marked in the prompt text.
TEST(ViewCli, PromptRecordedByTheRunnerIsShown) {
  rar::test::FixtureDataset fx;
  TempDir dir;
  rar::test::FakeVlmServer server;
  const std::string global =
      "--data " + q(fx.root()) + " --work " + q(dir.path() / "work") + " -q ";
  auto r = rar_eval(global + "run --method full-manual --items Chair/tiny --base-url " +
                    server.base_url() +
                    " --model fake-vlm --api-key-env '' --no-cache --concurrency 1 "
                    "--progress plain --out " +
                    q(dir.path() / "res"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  json line;
  {
    std::ifstream in(dir.path() / "res/results.jsonl");
    for (std::string l; std::getline(in, l);)
      if (json j = json::parse(l); j["type"] == "item") line = j;
  }
  ASSERT_TRUE(line.contains("prompt")) << line.dump();
  int images = 0;
  for (const auto& m : line["prompt"])
    for (const auto& c : m["content"]) images += c.contains("image");
  EXPECT_EQ(images, line["images"].get<int>());
  ASSERT_TRUE(fs::exists(dir.path() / "work/index.json"));
  // The run made every image's thumbnail as it wrote it: the view finds them all cached.
  for (const auto& m : line["prompt"])
    for (const auto& c : m["content"])
      if (c.contains("image"))
        EXPECT_TRUE(fs::exists(rar::thumbnail_path(
            dir.path() / "work", rar::sha256_file(c["image"].get<std::string>()))))
            << c["image"];

  auto v = rar_eval(global + "view " + q(dir.path() / "res") + " --resamples 20 --out " +
                    q(dir.path() / "site"));
  ASSERT_EQ(v.exit_code, 0) << v.out;
  std::string page;
  for (const auto& e : fs::directory_iterator(dir.path() / "site/runs/res/items"))
    page = slurp(e.path());
  EXPECT_NE(page.find("<img id=\"overview\""), std::string::npos);
  EXPECT_NE(page.find("[image 1: Chair/tiny, parts overview]"), std::string::npos) << page;
  EXPECT_NE(page.find("[image 2: Chair/tiny, page 0]"), std::string::npos);
  EXPECT_NE(page.find("Chair/tiny, page 1<br>"), std::string::npos);
  EXPECT_EQ(page.find("could not be read"), std::string::npos);
  // The retriever's hit is recorded (BM25: a score, no distance) and shown under each
  // thumbnail of the manual it found.
  ASSERT_TRUE(line.contains("retrieval_hits")) << line.dump();
  ASSERT_EQ(line["retrieval_hits"].size(), 1u);
  const json& hit = line["retrieval_hits"][0];
  EXPECT_EQ(hit["item"], line["retrieved"][0]);
  EXPECT_EQ(hit["retriever"], "bm25");
  EXPECT_TRUE(hit["distance"].is_null());
  EXPECT_TRUE(hit["score"].is_number());
  char label[64];
  std::snprintf(label, sizeof label, "<span class=\"score\">BM25 %.1f</span>",
                hit["score"].get<double>());
  EXPECT_NE(page.find(label), std::string::npos) << page;
}
