// The viewer's page models and its escaping: the HTML template engine escapes every value
// exactly once, and a site built from results holding hostile text (script tags, tag
// closers, Mustache-looking text, quotes in item names and configs, unicode, a 1 MB answer)
// shows that text as text.
#include "rar/view.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>

#include "captured_log.hpp"
#include "fixture_dataset.hpp"
#include "rar/assets.hpp"
#include "rar/image.hpp"
#include "rar/runner.hpp"
#include "rar/sim.hpp"
#include "rar/template.hpp"
#include "rar/util.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using rar::test::TempDir;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

std::size_t count(const std::string& hay, const std::string& needle) {
  std::size_t n = 0;
  for (std::size_t at = hay.find(needle); at != std::string::npos; at = hay.find(needle, at + 1))
    ++n;
  return n;
}

// The text of the element with id `id` (a <pre>): between its start tag and the next </pre>.
std::string pre_text(const std::string& html, const std::string& id) {
  const std::string open = "<pre id=\"" + id + "\">";
  const std::size_t a = html.find(open);
  if (a == std::string::npos) return "";
  const std::size_t b = html.find("</pre>", a);
  return html.substr(a + open.size(), b - a - open.size());
}

// HTML text back to the characters it stands for (the entities the engine writes).
std::string unescape(std::string s) {
  const std::pair<const char*, const char*> entities[] = {
      {"&lt;", "<"}, {"&gt;", ">"}, {"&quot;", "\""}, {"&apos;", "'"}, {"&amp;", "&"}};
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    bool hit = false;
    for (const auto& [e, c] : entities)
      if (s.compare(i, std::strlen(e), e) == 0) {
        out += c;
        i += std::strlen(e);
        hit = true;
        break;
      }
    if (!hit) out += s[i++];
  }
  return out;
}

const std::string kScript = "<script>alert(1)</script>";

// The hostile answers, each the raw_text of one line.
std::vector<std::string> hostile_answers() {
  return {kScript + " [[0, 1]]",
          "</textarea><textarea> [[0,1],[0,2]]",
          "</pre><img src=x onerror=1> [[0, 2]]",
          "{{x}} {{{y}}} {{> z}} {{#a}}b{{/a}} [[1, 2]]",
          "quotes \"'&<> and unicode: Stuhl ✓ 椅子 😀 [[0, 1]]",
          std::string(1 << 20, 'a') + "&<tail> [[0, 1]]"};
}

// A closed-loop episode of `item` with the given answers (one question each, as the sim
// stage records them), written by the sim stage's own writer to `file`.
void write_closed_loop_episode(const fs::path& file, const std::string& item,
                               const std::vector<rar::AnswerRecord>& answers) {
  rar::sim::Episode ep;
  ep.item = item;
  ep.parts = 3;
  ep.outcome = "partial";
  ep.valid_placed = 2;
  ep.stop_reason = "chooser said done";
  for (std::size_t i = 0; i < answers.size(); ++i) {
    rar::RequestRecord request;
    request.images = 1;
    request.retrieved = {item};
    request.prompt = {rar::PromptMessage{"user", {rar::PromptPart{"Which part next?", {}}}}};
    const bool placed = i < 2;
    if (placed) {
      rar::sim::StepRecord step;
      step.part = static_cast<int>(i);
      step.valid = true;
      step.executed = true;
      step.chooser_raw = answers[i].raw_text.value_or("");
      ep.steps.push_back(step);
    }
    ep.questions.push_back({static_cast<int>(ep.steps.size()) - (placed ? 1 : 0),
                            placed ? "part" : "error", placed ? static_cast<int>(i) : -1, placed,
                            placed ? "" : "not taken: " + answers[i].raw_text.value_or("no answer"),
                            std::make_shared<const rar::RequestRecord>(request),
                            std::make_shared<const rar::AnswerRecord>(answers[i])});
  }
  fs::create_directories(file.parent_path());
  rar::write_file_atomic(file, rar::sim::episode_log_json(ep));
}

}  // namespace

TEST(HtmlTemplate, EscapesEveryValueExactlyOnce) {
  const std::string out =
      rar::render_html_template("t", "<p title=\"{{v}}\">{{v}}</p>{{{raw}}}",
                                json{{"v", "<b>&amp;\"'"}, {"raw", "<i>ok</i>"}});
  EXPECT_EQ(
      out,
      "<p title=\"&lt;b&gt;&amp;amp;&quot;&apos;\">&lt;b&gt;&amp;amp;&quot;&apos;</p><i>ok</i>");
}

TEST(HtmlTemplate, ValuesThatLookLikeMustacheStayText) {
  const std::string out =
      rar::render_html_template("t", "{{v}}", json{{"v", "{{x}} {{> p}} {{{y}}}"}, {"x", "BAD"}});
  EXPECT_EQ(out, "{{x}} {{&gt; p}} {{{y}}}");
}

TEST(HtmlTemplate, SectionsListsPartialsAndNumbers) {
  const json v{{"rows", json::array({json{{"n", 1}}, json{{"n", 2.5}}})},
               {"show", false},
               {"names", json::array({"a<", "b"})}};
  const std::string out = rar::render_html_template(
      "t", "{{#rows}}[{{n}}]{{/rows}}{{#show}}X{{/show}}{{^show}}hidden{{/show}}{{> p}}", v,
      {{"p", "{{#names}}<{{.}}>{{/names}}"}});
  EXPECT_EQ(out, "[1][2.5]hidden<a&lt;><b>");
}

TEST(HtmlTemplate, MissingValueOrPartialIsAnErrorNamingIt) {
  try {
    rar::render_html_template("page.mustache", "{{#rows}}{{nope}}{{/rows}}",
                              json{{"rows", json::array({json::object()})}});
    FAIL() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("page.mustache"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("{{nope}}"), std::string::npos);
  }
  EXPECT_THROW(rar::render_html_template("t", "{{> gone}}", json::object()), std::invalid_argument);
  EXPECT_THROW(rar::render_html_template("t", "{{#open}}", json{{"open", true}}),
               std::invalid_argument);
}

TEST(Slug, SafeForFileNamesAndCollisionFree) {
  const std::string a = rar::view::slug("Chair/applaro"), b = rar::view::slug("Chair_applaro");
  EXPECT_EQ(b, "Chair_applaro");  // nothing replaced: as it is
  EXPECT_NE(a, b);
  EXPECT_EQ(a.rfind("Chair_applaro-", 0), 0u) << a;
  for (const std::string& id :
       std::vector<std::string>{"../../etc/passwd", "a b\"'<>&", ".hidden", "",
                                "rag-images/k=3/within", std::string(300, 'x')}) {
    const std::string s = rar::view::slug(id);
    EXPECT_FALSE(s.empty());
    EXPECT_LE(s.size(), 89u);
    EXPECT_NE(s.front(), '.');
    EXPECT_TRUE(std::regex_match(s, std::regex("[A-Za-z0-9._-]+"))) << s;
  }
}

TEST(GraphModel, OneLayoutTpFpFnWithDistinctLineStyles) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  const rar::Item* item = ds.find("Table/low");  // truth 0-1 0-2 0-3 0-4
  ASSERT_TRUE(item);
  const json g = rar::view::graph_model(*item, {{0, 1}, {0, 2}, {1, 2}});
  EXPECT_EQ(g["tp"], 2);
  EXPECT_EQ(g["fp"], 1);
  EXPECT_EQ(g["fn"], 2);
  EXPECT_EQ(g["nodes"].size(), 5u);
  std::set<std::string> dashes, colours;
  for (const auto& l : g["legend"]) {
    dashes.insert(l["dash"]);
    colours.insert(l["colour"]);
  }
  EXPECT_EQ(dashes.size(), 3u);  // line style differs, not colour alone
  EXPECT_EQ(colours.size(), 3u);
  // Every edge starts and ends on a node of the one layout.
  std::set<std::pair<std::string, std::string>> nodes;
  auto s = [](const json& v) { return v.get<std::string>(); };
  for (const auto& n : g["nodes"]) nodes.insert({s(n["x"]), s(n["y"])});
  for (const auto& e : g["edges"]) {
    EXPECT_TRUE(nodes.count({s(e["x1"]), s(e["y1"])}));
    EXPECT_TRUE(nodes.count({s(e["x2"]), s(e["y2"])}));
  }
}

// A site from results that hold every hostile answer, a hostile config id and a hostile item
// name: each shows as text, escaped exactly once; the pages hold no script but the viewer's.
TEST(ViewSite, HostileResultsAreEscapedExactlyOnce) {
  TempDir dir;
  // A dataset with a hostile item name beside one plain item.
  const std::string hostile_name = R"(q<script>\"'&<>ü)";  // JSON text: q<script>"'&<>ü
  rar::test::write_text(
      dir.path() / "data/main_data.json",
      "[" + rar::test::main_data_entry("Chair", hostile_name, 3, {{0, 1}, {0, 2}}) + ",\n" +
          rar::test::main_data_entry("Table", "plain", 3, {{0, 1}, {1, 2}}) + "]\n");
  const rar::Dataset ds = rar::Dataset::load(dir.path() / "data");
  const std::string hostile_item = "Chair/q<script>\"'&<>ü";
  ASSERT_TRUE(ds.find(hostile_item));

  // A work dir with an overview and a page per item in its index.
  const fs::path work = dir.path() / "work";
  rar::Image img{8, 6, 3, 8, std::vector<std::uint8_t>(8 * 6 * 3, 200)};
  rar::WorkIndex index;
  for (const std::string id : {hostile_item, std::string("Table/plain")}) {
    const std::string stem = rar::view::slug(id);
    const fs::path ov = work / "overviews" / (stem + ".png"),
                   page = work / "pages" / stem / "000.png";
    fs::create_directories(page.parent_path());
    fs::create_directories(ov.parent_path());
    rar::write_png(ov, img);
    rar::write_png(page, img);
    index[id].overview = ov;
    index[id].pages = {page};
  }
  rar::update_work_index(work, index);
  const rar::WorkIndex back = rar::read_work_index(work);
  ASSERT_EQ(back.size(), 2u);

  const std::string hostile_config = "zero-shot<script>alert(2)</script>\"'&<>";
  const auto answers = hostile_answers();
  std::string lines =
      json{{"type", "run"}, {"version", 1}, {"started_at", "2026-01-02T03:04:05Z"}}.dump() + "\n";
  int n = 0;
  for (const std::string& config : {hostile_config, std::string("full-manual")})
    for (const std::string& item : {hostile_item, std::string("Table/plain")}) {
      const std::string answer = answers[n++ % answers.size()];
      json prompt = json::array(
          {json{{"role", "system"},
                {"content", json::array({json{{"text", kScript + " system"}}})}},
           json{{"role", "user"},
                {"content", json::array({json{{"text", "Parts of " + item + ":"}},
                                         json{{"image", back.at(item).overview.string()}},
                                         json{{"text", "</pre>retrieved:"}},
                                         json{{"image", back.at(item).pages[0].string()}}})}}});
      lines +=
          json{{"type", "item"},
               {"version", 1},
               {"config", config},
               {"method", "zero-shot"},
               {"item", item},
               {"status", "ok"},
               {"reason", ""},
               {"edges", json::array({json::array({0, 1})})},
               {"raw_text", answer},
               {"parse_strategy", "prose"},
               {"served_model", "<b>model</b>"},
               {"usage", {{"prompt_tokens", 10}, {"completion_tokens", 5}}},
               {"retrieved", json::array({item})},
               {"retrieval_hits",
                json::array({json{
                    {"item", item}, {"score", 0.8}, {"distance", 0.41}, {"retriever", "clip"}}})},
               {"prompt", prompt}}
              .dump() +
          "\n";
    }
  // The rest of the corpus on more lines of a third config.
  for (std::size_t k = 0; k < answers.size(); ++k)
    lines += json{{"type", "item"},
                  {"version", 1},
                  {"config", "c" + std::to_string(k)},
                  {"method", "zero-shot"},
                  {"item", k == 0 ? hostile_item : std::string("Table/plain")},
                  {"status", "parse_error"},
                  {"reason", answers[k].substr(0, 64)},
                  {"edges", json::array()},
                  {"raw_text", answers[k]}}
                 .dump() +
             "\n";
  rar::test::write_text(dir.path() / "results/run<1>/results.jsonl", lines);
  // A closed-loop episode of the plain item whose questions hold the hostile answers (as
  // raw text, chooser error, served model and parse strategy).
  std::vector<rar::AnswerRecord> hostile_questions;
  for (const std::string& answer : answers) {
    rar::AnswerRecord a;
    a.model = "m";
    a.served_model = "<b>model</b>";
    a.raw_text = answer;
    a.parse_strategy = kScript;
    hostile_questions.push_back(a);
  }
  write_closed_loop_episode(dir.path() / "results/run<1>/sim/Table_plain.episode.json",
                            "Table/plain", hostile_questions);
  rar::write_png(dir.path() / "results/run<1>/sim/Table_plain.contact.png", img);

  rar::view::SiteOptions o;
  o.work_dir = work;
  o.resamples = 50;
  o.plots = false;
  o.floors = {"complete"};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  const fs::path out = dir.path() / "site";
  const auto stats = rar::view::write_site({dir.path() / "results/run<1>"}, ds, out, o);
  EXPECT_EQ(stats.runs, 1);
  EXPECT_EQ(stats.item_pages, 4 + static_cast<int>(answers.size()));
  EXPECT_EQ(stats.thumbnails, 4 + 1);  // the overviews and pages, the episode's contact sheet
  EXPECT_EQ(stats.missing_images, 0);

  std::set<std::string> seen;         // answers found, unescaped, in some page's raw-answer
  std::set<std::string> seen_in_sim;  // and in a closed-loop question's raw answer
  std::size_t pages = 0, scored = 0, sim_pages = 0;
  for (const auto& e : fs::recursive_directory_iterator(out)) {
    if (e.path().extension() != ".html") continue;
    ++pages;
    const std::string html = slurp(e.path());
    SCOPED_TRACE(e.path().string());
    EXPECT_EQ(html.find("<script>alert"), std::string::npos);
    EXPECT_EQ(html.find("</textarea>"), std::string::npos);
    EXPECT_EQ(html.find("<img src=x"), std::string::npos);
    EXPECT_EQ(html.find("<b>model"), std::string::npos);
    EXPECT_EQ(html.find("&amp;lt;"), std::string::npos);  // never escaped twice
    EXPECT_EQ(html.find("&amp;amp;"), std::string::npos);
    EXPECT_EQ(html.find("&amp;quot;"), std::string::npos);
    EXPECT_EQ(count(html, "<script>"), 1u);  // the viewer's own, inlined from view.js
    EXPECT_EQ(html.find("http://"), std::string::npos);
    EXPECT_EQ(html.find("https://"), std::string::npos);
    EXPECT_NE(html.find("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"),
              std::string::npos);
    const std::string raw = pre_text(html, "raw-answer");
    if (!raw.empty()) {
      EXPECT_EQ(raw.find('<'), std::string::npos);
      seen.insert(unescape(raw));
    }
    // The closed loop's answers, one <pre class="sim-raw"> each, escaped exactly once.
    const std::string open = "<pre class=\"sim-raw\">";
    for (std::size_t at = html.find(open); at != std::string::npos; at = html.find(open, at + 1)) {
      const std::size_t end = html.find("</pre>", at);
      const std::string text = html.substr(at + open.size(), end - at - open.size());
      EXPECT_EQ(text.find('<'), std::string::npos);
      seen_in_sim.insert(unescape(text));
    }
    if (html.find("<table id=\"sim-questions\">") != std::string::npos) {
      ++sim_pages;
      EXPECT_NE(html.find("<td class=\"parse\">&lt;script&gt;alert(1)&lt;/script&gt;</td>"),
                std::string::npos);
    }
    // Every recorded image but the overview came from the item of the line's CLIP hit.
    if (html.find("<section id=\"retrieved\">") != std::string::npos &&
        html.find("class=\"thumb\"") != std::string::npos)
      scored += html.find("<span class=\"score\">CLIP distance 0.41</span>") != std::string::npos;
    const std::string prompt = pre_text(html, "prompt");
    if (!prompt.empty() && prompt.find("system") != std::string::npos)
      EXPECT_NE(prompt.find("&lt;script&gt;alert(1)&lt;/script&gt; system"), std::string::npos);
  }
  EXPECT_EQ(pages, 1 + 1 + 4 + answers.size() + stats.compare_pages);
  EXPECT_EQ(scored, 4u) << "the four lines with a prompt show their hit's CLIP distance";
  for (const std::string& a : answers) EXPECT_TRUE(seen.count(a)) << a.substr(0, 60);
  for (const std::string& a : answers) EXPECT_TRUE(seen_in_sim.count(a)) << a.substr(0, 60);
  // The plain item's pages (its line of each config) show its episode's questions.
  EXPECT_EQ(sim_pages, 2u + answers.size() - 1);

  // The run page carries the hostile config and item in data attributes, escaped once.
  const fs::path run_dir = out / "runs" / rar::view::slug("run<1>");
  const std::string run_page = slurp(run_dir / "index.html");
  const std::string config_html =
      "zero-shot&lt;script&gt;alert(2)&lt;/script&gt;&quot;&apos;&amp;&lt;&gt;";
  const std::string item_html = "Chair/q&lt;script&gt;&quot;&apos;&amp;&lt;&gt;ü";
  EXPECT_NE(run_page.find("data-config=\"" + config_html + "\""), std::string::npos);
  EXPECT_NE(run_page.find("data-item=\"" + item_html + "\""), std::string::npos);
  // The report's tables, spliced into the page unescaped ({{{html}}} in run.mustache), were
  // rendered by the escaping engine: the hostile config names their rows (main results,
  // paired tests), the hostile item is a failed item of c0, each escaped exactly once.
  std::string report_tables;
  for (std::size_t at = run_page.find("<section class=\"report-table\""); at != std::string::npos;
       at = run_page.find("<section class=\"report-table\"", at + 1))
    report_tables += run_page.substr(at, run_page.find("</section>", at) - at);
  ASSERT_FALSE(report_tables.empty());
  EXPECT_EQ(report_tables.find("<script"), std::string::npos);
  EXPECT_NE(report_tables.find("<td>" + config_html + "</td>"), std::string::npos) << report_tables;
  EXPECT_NE(report_tables.find(item_html), std::string::npos) << report_tables;
  EXPECT_NE(run_page.find("<table id=\"items\">"), std::string::npos);
  EXPECT_NE(run_page.find("<table id=\"paired\">"), std::string::npos);
  const std::string home = slurp(out / "index.html");
  EXPECT_NE(home.find("<tr class=\"run\" data-run=\"" + rar::view::slug("run<1>") + "\">"),
            std::string::npos);
}

// A category is spliced into the report tables too (F1 by category: a row per category, a
// column per method) and into the run page's filters: a hostile one shows as text there,
// escaped exactly once, beside a hostile config in the same tables.
TEST(ViewSite, HostileCategoryInTheReportTablesIsEscapedOnce) {
  TempDir dir;
  const std::string category_json = R"(Cat<script>&\"')";  // JSON text: Cat<script>&"'
  rar::test::write_text(
      dir.path() / "data/main_data.json",
      "[" + rar::test::main_data_entry(category_json, "x", 3, {{0, 1}, {1, 2}}) + "]\n");
  const rar::Dataset ds = rar::Dataset::load(dir.path() / "data");
  const std::string item = "Cat<script>&\"'/x";
  ASSERT_TRUE(ds.find(item));
  const std::string config = "cfg<script>&\"'";
  rar::test::write_text(
      dir.path() / "results/r/results.jsonl",
      json{{"type", "run"}, {"version", 1}, {"started_at", "2026-01-02T03:04:05Z"}}.dump() + "\n" +
          json{{"type", "item"},
               {"version", 1},
               {"config", config},
               {"method", "zero-shot"},
               {"item", item},
               {"status", "ok"},
               {"edges", json::array({json::array({0, 1})})},
               {"raw_text", "[[0, 1]]"}}
              .dump() +
          "\n");
  rar::view::SiteOptions o;
  o.work_dir = dir.path() / "work";
  o.resamples = 20;
  o.plots = false;
  o.floors = {"chain"};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  const fs::path out = dir.path() / "site";
  rar::view::write_site({dir.path() / "results/r"}, ds, out, o);
  const std::string page = slurp(out / "runs" / rar::view::slug("r") / "index.html");
  std::string tables;
  for (std::size_t at = page.find("<section class=\"report-table\""); at != std::string::npos;
       at = page.find("<section class=\"report-table\"", at + 1))
    tables += page.substr(at, page.find("</section>", at) - at);
  ASSERT_NE(tables.find("id=\"table-by_category\""), std::string::npos) << tables;
  EXPECT_EQ(tables.find("<script"), std::string::npos);
  EXPECT_EQ(tables.find("&amp;amp;"), std::string::npos);  // never escaped twice
  EXPECT_NE(tables.find("<td>Cat&lt;script&gt;&amp;&quot;&apos;</td>"), std::string::npos)
      << tables;
  EXPECT_NE(tables.find("<td>cfg&lt;script&gt;&amp;&quot;&apos;</td>"), std::string::npos)
      << tables;
  EXPECT_EQ(count(page, "<script>"), 1u);  // the viewer's own
}

TEST(WorkIndex, MergesAndStoresPathsRelativeToTheWorkDir) {
  TempDir dir;
  const fs::path work = dir.path() / "w";
  rar::update_work_index(work, {{"A/x", {work / "overviews/a.png", {}}}});
  rar::update_work_index(work, {{"A/x", {{}, {work / "pages/p/0.png", work / "pages/p/1.png"}}},
                                {"B/y", {work / "overviews/b.png", {}}}});
  const json j = json::parse(slurp(work / "index.json"));
  EXPECT_EQ(j["version"], rar::kWorkIndexVersion);
  EXPECT_EQ(j["items"]["A/x"]["overview"], "overviews/a.png");
  EXPECT_EQ(j["items"]["A/x"]["pages"][1], "pages/p/1.png");
  const rar::WorkIndex back = rar::read_work_index(work);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back.at("A/x").overview, fs::absolute(work) / "overviews/a.png");
  EXPECT_EQ(back.at("A/x").pages.size(), 2u);
  rar::test::write_text(work / "index.json", "[1]");
  EXPECT_THROW(rar::read_work_index(work), rar::DataError);
}

// A sim episode in the results dir's sim/ shows on the item's page: outcome, contact sheet,
// steps (the chooser's text escaped like every other value).
TEST(ViewSite, ShowsTheSimEpisodeOfAnItem) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  const fs::path results = dir.path() / "res";
  rar::test::write_text(results / "results.jsonl",
                        json{{"type", "item"},
                             {"version", 1},
                             {"config", "chain"},
                             {"method", "chain"},
                             {"item", "Chair/tiny"},
                             {"status", "ok"},
                             {"reason", ""},
                             {"offline", true},
                             {"edges", json::array({json::array({0, 1}), json::array({1, 2})})}}
                                .dump() +
                            "\n");
  json episode{{"item", "Chair/tiny"},
               {"parts", 3},
               {"outcome", "partial"},
               {"valid_placed", 2},
               {"stop_reason", "invalid step"},
               {"steps", json::array({json{{"step", 0},
                                           {"part", 1},
                                           {"valid", true},
                                           {"executed", true},
                                           {"fixed_to", json::array({0})},
                                           {"chooser", "<script>alert(1)</script>"}}})}};
  rar::test::write_text(results / "sim/Chair_tiny.episode.json", episode.dump());
  rar::write_png(results / "sim/Chair_tiny.contact.png",
                 rar::Image{40, 20, 3, 8, std::vector<std::uint8_t>(40 * 20 * 3, 90)});
  rar::view::SiteOptions o;
  o.work_dir = dir.path() / "work";
  o.resamples = 20;
  o.plots = false;
  o.floors = {};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  const auto stats = rar::view::write_site({results}, ds, dir.path() / "site", o);
  EXPECT_EQ(stats.thumbnails, 1);  // the contact sheet
  const fs::path page =
      dir.path() / "site/runs/res/items" / ("chain--" + rar::view::slug("Chair/tiny") + ".html");
  const std::string html = slurp(page);
  EXPECT_NE(html.find("<table id=\"sim-steps\">"), std::string::npos);
  EXPECT_NE(html.find("outcome <strong>partial</strong>"), std::string::npos);
  EXPECT_NE(html.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
  EXPECT_EQ(html.find("<script>alert"), std::string::npos);
  const std::smatch m = [&] {
    std::smatch s;
    std::regex_search(html, s, std::regex("<img class=\"contact\" src=\"([^\"]+)\""));
    return s;
  }();
  ASSERT_EQ(m.size(), 2u);
  EXPECT_TRUE(fs::exists(page.parent_path() / m[1].str())) << m[1];
  // An item with no episode says so.
  EXPECT_EQ(html.find("No sim episode"), std::string::npos);
}

// run --samples: the item page of a (config, item) shows its samples' answers side by
// side, each with its status, seed and F1 as scored_prediction scores it; a config of one
// sample has no such section.
TEST(ViewSite, ShowsTheSamplesOfAnItemSideBySide) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  const fs::path results = dir.path() / "res";
  std::string text;
  const std::vector<std::string> answers{R"({"connections": [[0, 1], [0, 2]]})",
                                         R"({"connections": [[0, 2]]})", "no list <here>"};
  for (int s = 0; s < 3; ++s) {
    json line{
        {"type", "item"},
        {"version", 1},
        {"config", "zero-shot"},
        {"method", "zero-shot"},
        {"item", "Chair/tiny"},
        {"status", s == 2 ? "parse_error" : "ok"},
        {"reason", ""},
        {"model", "m"},
        {"params", {{"temperature", 0.7}, {"max_tokens", 100}, {"top_p", 1}, {"seed", 5 + s}}},
        {"raw_text", answers[s]},
        {"edges", s == 0   ? json::array({json::array({0, 1}), json::array({0, 2})})
                  : s == 1 ? json::array({json::array({0, 2})})
                           : json::array()}};
    if (s > 0) line["sample"] = s;
    text += line.dump() + "\n";
  }
  rar::test::write_text(results / "results.jsonl", text);
  rar::view::SiteOptions o;
  o.work_dir = dir.path() / "work";
  o.resamples = 20;
  o.plots = false;
  o.floors = {};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  const auto stats = rar::view::write_site({results}, ds, dir.path() / "site", o);
  EXPECT_EQ(stats.item_pages, 1);  // one page per (config, item), its samples on it
  const std::string html = slurp(dir.path() / "site/runs/res/items" /
                                 ("zero-shot--" + rar::view::slug("Chair/tiny") + ".html"));
  ASSERT_NE(html.find("<section id=\"samples\">"), std::string::npos) << html;
  for (int s = 0; s < 3; ++s)
    EXPECT_NE(html.find("<h3>Sample " + std::to_string(s) + "</h3>"), std::string::npos) << s;
  EXPECT_NE(html.find("asked the item 3 times"), std::string::npos);
  EXPECT_NE(html.find("ok · F1 1.000 · 2 edges · seed 5"), std::string::npos) << html;
  EXPECT_NE(html.find("ok · F1 0.667 · 1 edges · seed 6"), std::string::npos) << html;
  EXPECT_NE(html.find("parse_error · F1 0.000 · 0 edges · seed 7"), std::string::npos) << html;
  EXPECT_NE(html.find("no list &lt;here&gt;"), std::string::npos);
}

// A closed-loop episode's questions show per step on the item's page: the answer, its
// validity, the raw answer, parse strategy, tokens, latency, cost and cache hit, from the
// typed answers the sim stage recorded; an episode log from before questions were recorded
// (the test above) shows its steps without them.
TEST(ViewSite, ShowsTheClosedLoopQuestionsPerStep) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  const fs::path results = dir.path() / "res";
  rar::test::write_text(results / "results.jsonl",
                        json{{"type", "item"},
                             {"version", 1},
                             {"config", "chain"},
                             {"method", "chain"},
                             {"item", "Chair/tiny"},
                             {"status", "ok"},
                             {"reason", ""},
                             {"offline", true},
                             {"edges", json::array({json::array({0, 1})})}}
                                .dump() +
                            "\n");
  std::vector<rar::AnswerRecord> answers(3);
  for (std::size_t i = 0; i < answers.size(); ++i) {
    rar::AnswerRecord& a = answers[i];
    a.model = "tiny-vlm";
    a.usage = {1200 + static_cast<long>(i), 0, 9};
    a.latency_s = i == 1 ? 0 : 0.25;
    a.cached = i == 1;
    if (i != 2) a.cost_usd = 0.0123;
    a.finish_reason = "stop";
  }
  answers[0].raw_text = R"({"next_part": 0, "done": false})";
  answers[0].parse_strategy = "strict";
  answers[1].raw_text = "```json\n{\"next_part\": 1}\n```";
  answers[1].parse_strategy = "fenced";
  answers[2].http_status = 503;  // a failed request: no answer
  write_closed_loop_episode(results / "sim/Chair_tiny.episode.json", "Chair/tiny", answers);
  rar::view::SiteOptions o;
  o.work_dir = dir.path() / "work";
  o.resamples = 20;
  o.plots = false;
  o.floors = {};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  rar::view::write_site({results}, ds, dir.path() / "site", o);
  const std::string html = slurp(dir.path() / "site/runs/res/items" /
                                 ("chain--" + rar::view::slug("Chair/tiny") + ".html"));
  ASSERT_NE(html.find("<table id=\"sim-questions\">"), std::string::npos);
  std::vector<std::string> rows;
  const std::regex row("<tr class=\"sim-question outcome-[a-z]+\">([\\s\\S]*?)</tr>");
  for (auto it = std::sregex_iterator(html.begin(), html.end(), row); it != std::sregex_iterator();
       ++it)
    rows.push_back((*it)[1].str());
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0],
            "<td>1</td><td>0</td><td class=\"choice\">part 0</td><td>yes</td><td "
            "class=\"parse\">strict</td><td>1200 / 9</td><td>0.25 s</td><td>$0.0123</td><td "
            "class=\"cached\">no</td><td><pre class=\"sim-raw\">{&quot;next_part&quot;: 0, "
            "&quot;done&quot;: false}</pre></td>");
  EXPECT_NE(rows[1].find("<td class=\"parse\">fenced</td><td>1201 / 9</td><td>0.00 s</td>"),
            std::string::npos)
      << rows[1];
  EXPECT_NE(rows[1].find("<td class=\"cached\">yes</td>"), std::string::npos) << rows[1];
  EXPECT_NE(rows[2].find("<td class=\"choice\">none<br><span class=\"chooser-error\">"),
            std::string::npos)
      << rows[2];
  EXPECT_NE(rows[2].find("<td>-</td><td class=\"parse\">-</td>"), std::string::npos) << rows[2];
  EXPECT_NE(rows[2].find("<td>unknown</td>"), std::string::npos) << rows[2];
  EXPECT_NE(rows[2].find("(no answer: HTTP 503)"), std::string::npos) << rows[2];
  EXPECT_NE(html.find("3 questions to tiny-vlm: 3603 prompt + 27 completion tokens, cost $0.0246 "
                      "(of the answers with a price), 1 answered from the response cache."),
            std::string::npos);
}

namespace {

// An item line of config `config` for `item` whose prompt names `images`.
std::string item_line(const std::string& config, const std::string& item,
                      const std::vector<fs::path>& images) {
  json content = json::array({json{{"text", "Parts of " + item}}});
  for (const fs::path& p : images) content.push_back(json{{"image", p.string()}});
  return json{{"type", "item"},
              {"version", 1},
              {"config", config},
              {"method", "zero-shot"},
              {"item", item},
              {"status", "ok"},
              {"reason", ""},
              {"edges", json::array({json::array({0, 1})})},
              {"raw_text", "[[0, 1]]"},
              {"prompt", json::array({json{{"role", "user"}, {"content", content}}})}}
             .dump() +
         "\n";
}

rar::view::SiteOptions site_options(const fs::path& work) {
  rar::view::SiteOptions o;
  o.work_dir = work;
  o.resamples = 20;
  o.plots = false;
  o.floors = {};
  o.templates_dir = fs::path(RAR_SOURCE_DIR) / "templates/view";
  return o;
}

std::set<std::string> files_under(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.insert(e.path().lexically_relative(dir).generic_string());
  return out;
}

}  // namespace

// A results line is untrusted: an image its prompt names outside the work dir and the
// dataset is never read (no thumbnail, no copy); the page says it is not from this run and
// the viewer warns naming it.
TEST(ViewSite, ReadsNoImageOutsideTheWorkDirAndTheDataset) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  const fs::path work = dir.path() / "work";
  const rar::Image img{8, 6, 3, 8, std::vector<std::uint8_t>(8 * 6 * 3, 120)};
  const fs::path inside = work / "overviews" / "ov.png";
  fs::create_directories(inside.parent_path());
  rar::write_png(inside, img);
  const fs::path photo = dir.path() / "private" / "photo.png";
  fs::create_directories(photo.parent_path());
  rar::write_png(photo, rar::Image{9, 9, 3, 8, std::vector<std::uint8_t>(9 * 9 * 3, 7)});
  // A symlink in the work dir to the private file is not "in the work dir" either.
  const fs::path link = work / "overviews" / "link.png";
  fs::create_symlink(photo, link);
  const fs::path sneaky = work / ".." / "private" / "photo.png";
  rar::test::write_text(dir.path() / "res/results.jsonl",
                        item_line("zero-shot", "Chair/tiny", {photo, inside}) +
                            item_line("zero-shot", "Table/mini", {inside, link, sneaky}));
  rar::view::SiteOptions o = site_options(work);
  o.copy_images = true;
  rar::test::CapturedLog log;
  const fs::path out = dir.path() / "site";
  const auto stats = rar::view::write_site({dir.path() / "res"}, ds, out, o);
  EXPECT_EQ(stats.thumbnails, 1);  // the work dir's overview only
  const std::string said = log.text();
  EXPECT_NE(said.find(photo.string()), std::string::npos) << said;
  EXPECT_NE(said.find(link.string()), std::string::npos) << said;
  EXPECT_NE(said.find("outside the work dir and the dataset"), std::string::npos) << said;
  // Nothing in the site came from the private file: one thumbnail, one copy, both of ov.png.
  const std::string photo_bytes = slurp(photo);
  for (const std::string& f : files_under(out)) EXPECT_NE(slurp(out / f), photo_bytes) << f;
  EXPECT_EQ(std::distance(fs::directory_iterator(out / "thumbs"), fs::directory_iterator()), 1);
  EXPECT_EQ(std::distance(fs::directory_iterator(out / "images"), fs::directory_iterator()), 1);
  const fs::path items = out / "runs" / "res" / "items";
  const std::string chair =
      slurp(items / ("zero-shot--" + rar::view::slug("Chair/tiny") + ".html"));
  EXPECT_NE(chair.find("Not from this run: the prompt names <code>" + photo.string()),
            std::string::npos)
      << chair;
  const std::string table =
      slurp(items / ("zero-shot--" + rar::view::slug("Table/mini") + ".html"));
  EXPECT_NE(table.find("<img id=\"overview\""), std::string::npos);
  EXPECT_NE(table.find("id=\"foreign-images\""), std::string::npos) << table;
  EXPECT_NE(table.find("<code>" + link.string() + "</code>"), std::string::npos) << table;
}

// "res/", "res/." and "x/.." name the run by the directory's real name (as report does),
// never by the slug of an empty string.
TEST(ViewSite, RunsAreNamedByTheirDirectorysRealName) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  for (const char* name : {"runA", "runB", "runC"})
    rar::test::write_text(dir.path() / name / "results.jsonl",
                          item_line("chain", "Chair/tiny", {}));
  fs::create_directories(dir.path() / "runC" / "sub");
  const fs::path out = dir.path() / "site";
  rar::view::write_site({dir.path().string() + "/runA/", dir.path() / "runB" / ".",
                         dir.path() / "runC" / "sub" / ".."},
                        ds, out, site_options(dir.path() / "work"));
  const std::string home = slurp(out / "index.html");
  for (const char* name : {"runA", "runB", "runC"}) {
    EXPECT_NE(home.find(std::string("data-run=\"") + name + "\""), std::string::npos) << name;
    EXPECT_TRUE(fs::exists(out / "runs" / name / "index.html")) << name;
  }
  EXPECT_EQ(home.find("e3b0c442"), std::string::npos) << "the slug of an empty name";
}

// Building into an existing site removes the pages the new one does not have, and nothing
// the site did not write (a user's notes, the lock file).
TEST(ViewSite, ARebuildRemovesItsStalePagesAndNothingElse) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  const fs::path res = dir.path() / "res", out = dir.path() / "site";
  rar::test::write_text(res / "results.jsonl", item_line("chain", "Chair/tiny", {}) +
                                                   item_line("chain", "Table/mini", {}) +
                                                   item_line("star", "Table/mini", {}));
  const auto o = site_options(dir.path() / "work");
  rar::view::write_site({res}, ds, out, o);
  const fs::path items = out / "runs" / "res" / "items";
  const fs::path table = items / ("chain--" + rar::view::slug("Table/mini") + ".html");
  ASSERT_TRUE(fs::exists(table));
  rar::test::write_text(out / "notes.txt", "mine");
  rar::test::write_text(items / "annotations.html", "mine too");
  const auto first = files_under(out);

  rar::test::write_text(res / "results.jsonl", item_line("chain", "Chair/tiny", {}));
  rar::test::write_text(dir.path() / "other" / "results.jsonl",
                        item_line("chain", "Chair/tiny", {}));
  rar::view::write_site({res}, ds, out, o);
  EXPECT_FALSE(fs::exists(table));
  EXPECT_TRUE(fs::exists(items / ("chain--" + rar::view::slug("Chair/tiny") + ".html")));
  EXPECT_EQ(slurp(out / "notes.txt"), "mine");
  EXPECT_EQ(slurp(items / "annotations.html"), "mine too");
  EXPECT_TRUE(fs::exists(out / ".lock"));
  // A run no longer given: its whole directory goes.
  rar::view::write_site({dir.path() / "other"}, ds, out, o);
  EXPECT_FALSE(fs::exists(items / ("chain--" + rar::view::slug("Chair/tiny") + ".html")));
  EXPECT_EQ(slurp(items / "annotations.html"), "mine too");  // so its dir stays
  EXPECT_TRUE(fs::exists(out / "runs" / "other" / "index.html"));
  EXPECT_FALSE(fs::exists(out / "runs" / "res" / "index.html"));
  EXPECT_EQ(slurp(out / "notes.txt"), "mine");
  EXPECT_LT(files_under(out).size(), first.size());
}

// An empty results dir is an error that says so, for the viewer as for the report.
TEST(ViewSite, AnEmptyResultsDirIsAnErrorSayingSo) {
  rar::test::FixtureDataset fx;
  const rar::Dataset ds = fx.load();
  TempDir dir;
  rar::test::write_text(dir.path() / "empty" / "results.jsonl", "");
  try {
    rar::view::write_site({dir.path() / "empty"}, ds, dir.path() / "site",
                          site_options(dir.path() / "work"));
    ADD_FAILURE() << "an empty results dir made a site";
  } catch (const rar::DataError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find((dir.path() / "empty").string()), std::string::npos) << what;
    EXPECT_NE(what.find("the results dir is empty"), std::string::npos) << what;
  }
}
