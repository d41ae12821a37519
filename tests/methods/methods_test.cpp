// The request builder with the real assets and retrieval stages: the same baseline and
// instruction for every method, and only the retrieved material differing. On the fixture
// dataset (tests/fixture_dataset.hpp), which every machine has, except where the real
// data's retrieval is the point (cross-category retrieval leaving the category).
#include "rar/methods.hpp"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <set>

#include "fixture_dataset.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;

std::string all_text(const Message& m) {
  std::string s;
  for (const ContentPart& p : m.content) s += p.text + "\n";
  return s;
}

class MethodsTest : public ::testing::Test {
 protected:
  // Loads the dataset under `root` with its derived assets in `work_dir`.
  void load(const fs::path& root, const fs::path& work_dir) {
    ds = std::make_unique<Dataset>(Dataset::load(root));
    MaterialOptions mo;
    mo.work_dir = work_dir;
    mo.render_workers = 2;
    mo.rag_retriever = "thumbnail";
    mo.rag_query = "overview";
    materials = make_stage_materials(*ds, mo);
    prompts = std::make_unique<PromptSet>(PromptSet::load(PromptSet::default_dir()));
  }
  std::unique_ptr<Dataset> ds;
  std::unique_ptr<MaterialSource> materials;
  std::unique_ptr<PromptSet> prompts;
};

TEST_F(MethodsTest, MethodsDifferOnlyInWhatTheyRetrieve) {
  test::FixtureDataset fixture;
  test::TempDir work;  // this test's renders alone
  load(fixture.root(), work.path());
  // 4 parts, truth (0,1) (0,2) (0,3); its category holds Chair/tiny and Chair/stool too.
  const Item& item = *ds->find("Chair/small");
  RequestBuilder builder(*prompts, *materials);
  int pages = static_cast<int>(materials->manual_pages(item).size());
  ASSERT_GT(pages, 1);

  std::map<std::string, BuiltRequest> built;
  for (const std::string& m : {"zero-shot", "cover-page", "full-manual", "oracle"})
    built[m] = builder.build({m}, item);
  built["rag-images"] = builder.build({"rag-images", 2, RetrievalScope::kWithin}, item);

  EXPECT_EQ(built["zero-shot"].images, 1);
  EXPECT_EQ(built["cover-page"].images, 2);
  EXPECT_EQ(built["full-manual"].images, 1 + pages);
  EXPECT_EQ(built["oracle"].images, 1);
  EXPECT_EQ(built["full-manual"].retrieved, std::vector<std::string>{"Chair/small"});

  const BuiltRequest& rag = built["rag-images"];
  ASSERT_EQ(rag.retrieved.size(), 2u);
  int rag_pages = 1;
  for (const std::string& id : rag.retrieved) {
    EXPECT_NE(id, item.id());
    EXPECT_EQ(id.rfind("Chair/", 0), 0u) << id;
    const Item* other = ds->find(id);
    rag_pages += static_cast<int>(materials->manual_pages(*other).size());
    EXPECT_NE(all_text(rag.request.messages[1]).find("Chair " + other->name), std::string::npos)
        << "example manual not labelled with its name: " << id;
  }
  EXPECT_EQ(rag.images, rag_pages);

  const ChatRequest& base = built["zero-shot"].request;
  for (const auto& [m, b] : built) {
    ASSERT_EQ(b.request.messages.size(), 2u) << m;
    EXPECT_EQ(b.request.messages[0].content[0].text, base.messages[0].content[0].text) << m;
    const auto& user = b.request.messages[1].content;
    EXPECT_EQ(user[0].text, base.messages[1].content[0].text) << m;          // baseline
    EXPECT_EQ(user[1].image, base.messages[1].content[1].image) << m;        // parts overview
    EXPECT_EQ(user.back().text, base.messages[1].content.back().text) << m;  // answer format
    EXPECT_TRUE(b.request.response_format.has_value()) << m;
  }
  std::string baseline = base.messages[1].content[0].text;
  EXPECT_NE(baseline.find("Chair"), std::string::npos);
  EXPECT_NE(baseline.find("small"), std::string::npos);
  EXPECT_NE(baseline.find("part_3"), std::string::npos);  // 4 parts: part_0 .. part_3
  EXPECT_NE(base.messages[0].content[0].text.find("parts overview"), std::string::npos);

  // Only the oracle carries the truth.
  std::string truth = R"({"connections":[{"part1":0,"part2":1})";
  EXPECT_NE(all_text(built["oracle"].request.messages[1]).find(truth), std::string::npos);
  EXPECT_EQ(all_text(built["full-manual"].request.messages[1]).find(truth), std::string::npos);
}

// On the real data: with 101 other items there is a real choice to make, and the nearest
// covers are the real ones.
TEST_F(MethodsTest, CrossCategoryRetrievalMayLeaveTheCategory) {
  RAR_REQUIRE_REAL_DATA(dir);
  load(dir, RAR_TEST_WORK_DIR);  // shared by the suites: renders are content-addressed
  const Item& item = *ds->find("Bench/applaro");
  RequestBuilder builder(*prompts, *materials);
  BuiltRequest within = builder.build({"rag-images", 5, RetrievalScope::kWithin}, item);
  BuiltRequest cross = builder.build({"rag-images", 5, RetrievalScope::kCross}, item);
  for (const std::string& id : within.retrieved) EXPECT_EQ(id.rfind("Bench/", 0), 0u) << id;
  for (const std::string& id : cross.retrieved) EXPECT_NE(id, item.id());
  EXPECT_EQ(cross.retrieved.size(), 5u);
  // Cross-category retrieval really leaves the category: the nearest covers of the other
  // 101 items are not all benches (with these covers, Tables and Chairs come first).
  EXPECT_TRUE(std::any_of(cross.retrieved.begin(), cross.retrieved.end(),
                          [](const std::string& id) { return id.rfind("Bench/", 0) != 0; }));
  EXPECT_NE(cross.retrieved, within.retrieved);
}

TEST(Prompts, MissingPlaceholderValueAndMissingDir) {
  PromptSet p = PromptSet::load(PromptSet::default_dir());
  EXPECT_THROW(p.render("baseline", {{"category", "Chair"}}), std::invalid_argument);
  try {
    p.render("baseline", {{"category", "Chair"}});
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "prompt template baseline.txt: no value for {{name}}");
  }
  EXPECT_THROW(p.render("no-such-template", {}), std::invalid_argument);
  EXPECT_THROW(PromptSet::load("/nonexistent/prompts"), DataError);
  EXPECT_EQ(p.legacy_digest().size(), 64u);
}

// Prompts are plain text: the oracle's JSON reaches the model as written, not HTML-escaped.
TEST(Prompts, ValuesAreInsertedVerbatim) {
  PromptSet p = PromptSet::load(PromptSet::default_dir());
  const std::string doc = R"({"connections": [{"part1": 0, "part2": 2}], "note": "<a & b>"})";
  const std::string oracle = p.render("oracle", {{"connections", doc}});
  EXPECT_NE(oracle.find(doc), std::string::npos) << oracle;
  EXPECT_EQ(oracle.find("&quot;"), std::string::npos) << oracle;
  const std::string base = p.render(
      "baseline",
      {{"category", "Chair"}, {"name", "\"ek\" <&>"}, {"parts_ct", "3"}, {"last_part", "2"}});
  EXPECT_NE(base.find("- Name: \"ek\" <&>"), std::string::npos) << base;
}

TEST(MethodConfig, Ids) {
  EXPECT_EQ((MethodConfig{"full-manual"}).id(), "full-manual");
  EXPECT_EQ((MethodConfig{"full-manual", 5, RetrievalScope::kCross}).id(), "full-manual");
  EXPECT_EQ((MethodConfig{"rag-images", 5, RetrievalScope::kCross}).id(), "rag-images/k=5/cross");
  EXPECT_THROW(parse_retrieval_scope("everywhere"), std::invalid_argument);
}

// The registry is the list of methods: the paper's five in report order (any later method
// after or between them), each complete; a method takes k and a scope exactly when it
// retrieves examples, and its prompt files load.
TEST(MethodRegistry, EveryMethodIsCompleteAndThePapersAreInReportOrder) {
  const std::vector<std::string> paper{"zero-shot", "cover-page", "rag-images", "full-manual",
                                       "oracle"};
  std::vector<std::string> seen;
  for (const std::string& n : method_names())
    if (std::find(paper.begin(), paper.end(), n) != paper.end()) seen.push_back(n);
  EXPECT_EQ(seen, paper);
  ASSERT_EQ(method_registry().size(), method_names().size());
  const PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  std::set<std::string> names;
  for (const MethodSpec& m : method_registry()) {
    EXPECT_TRUE(names.insert(m.name).second) << m.name << " twice";
    EXPECT_EQ(find_method(m.name), &m);
    EXPECT_TRUE(is_method(m.name));
    EXPECT_FALSE(m.summary.empty()) << m.name;
    EXPECT_TRUE(m.retrieve) << m.name;
    EXPECT_EQ(m.takes_k, m.uses_example_retrieval) << m.name;
    EXPECT_EQ(m.takes_scope, m.uses_example_retrieval) << m.name;
    for (const std::string& t : PromptSet::templates_of(m))
      EXPECT_NO_THROW(prompts.text(t)) << m.name << ": " << t;
  }
  EXPECT_TRUE(find_method("rag-images")->uses_example_retrieval);
  EXPECT_TRUE(find_method("cover-page")->uses_document_retrieval);
  EXPECT_TRUE(find_method("full-manual")->uses_document_retrieval);
  EXPECT_FALSE(find_method("zero-shot")->uses_document_retrieval);
  EXPECT_FALSE(find_method("oracle")->uses_example_retrieval);
  EXPECT_EQ(find_method("few-shot"), nullptr);
  EXPECT_FALSE(is_method("chain"));  // a predictor, not a method
}

// Run configs multiply k and scope for the methods that take them, in the order given.
TEST(MethodRegistry, ExpansionFollowsTheParametersAMethodTakes) {
  auto configs = expand_run_configs({"oracle", "rag-images", "zero-shot"}, {1, 3},
                                    {RetrievalScope::kWithin, RetrievalScope::kCross});
  std::vector<std::string> ids;
  for (const RunConfig& c : configs) ids.push_back(c.id());
  EXPECT_EQ(ids, (std::vector<std::string>{"oracle", "rag-images/k=1/within",
                                           "rag-images/k=1/cross", "rag-images/k=3/within",
                                           "rag-images/k=3/cross", "zero-shot"}));
  EXPECT_EQ(configs.front().method.k, 3);  // defaults where a method takes no k
  try {
    expand_run_configs({"rag-images"}, {}, {RetrievalScope::kWithin});
    ADD_FAILURE() << "no --k accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "rag-images needs at least one --k");
  }
  EXPECT_THROW(expand_run_configs({"rag-images"}, {0}, {RetrievalScope::kWithin}),
               std::invalid_argument);
  EXPECT_NO_THROW(expand_run_configs({"zero-shot"}, {0}, {}));  // k is not zero-shot's
}

// The legacy digest hashes the templates of the five original methods in their order from
// before the registry, so runs started before per-config fingerprints still resume.
TEST(Prompts, DigestKeepsItsOrder) {
  const fs::path dir = PromptSet::default_dir();
  std::string all;
  for (const char* name : {"system", "baseline", "cover_page", "full_manual", "rag_intro",
                           "rag_example", "oracle", "answer"})
    all += std::string(name) + ".txt\n" + read_file(dir / (std::string(name) + ".txt")) + "\n";
  all += "response_format.json\n" + read_file(dir / "response_format.json") + "\n";
  EXPECT_EQ(PromptSet::load(dir).legacy_digest(), sha256_hex(all));
}

// Item ids recorded as page "images": what the builder sends, without the dataset.
class FakeMaterials : public MaterialSource {
 public:
  explicit FakeMaterials(std::vector<Item> items) : items_(std::move(items)) {}
  fs::path overview_image(const Item& item) override { return item.name + "-overview.png"; }
  std::vector<fs::path> manual_pages(const Item& item) override {
    return {item.name + "-p0.png", item.name + "-p1.png", item.name + "-p2.png"};
  }
  RetrievalHit find_manual(const Item& target) override { return {&target, 12.5, -1, "bm25"}; }
  std::vector<RetrievalHit> similar_items(const Item& target, int k, RetrievalScope) override {
    std::vector<RetrievalHit> out;
    for (const Item& i : items_)
      if (i.id() != target.id() && static_cast<int>(out.size()) < k)
        out.push_back({&i, 0.9 - 0.1 * out.size(), 0.2 + 0.2 * out.size(), "clip"});
    return out;
  }

 private:
  std::vector<Item> items_;
};

// Every registered method builds through its hook: shared messages around what it retrieved.
TEST(MethodRegistry, EveryMethodBuildsThroughItsHook) {
  std::vector<Item> items(3);
  for (int i = 0; i < 3; ++i) {
    items[i].category = "Chair";
    items[i].name = "c" + std::to_string(i);
    items[i].parts_ct = 3;
    items[i].connections = {{0, 1}, {1, 2}};
  }
  FakeMaterials materials(items);
  PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  RequestBuilder builder(prompts, materials);
  // The paper's methods' images; every method sends at least the overview.
  std::map<std::string, int> images = {
      {"zero-shot", 1}, {"cover-page", 2}, {"rag-images", 7}, {"full-manual", 4}, {"oracle", 1}};
  for (const MethodSpec& m : method_registry()) {
    BuiltRequest b = builder.build({m.name, 2, RetrievalScope::kWithin}, items[0]);
    if (images.count(m.name)) EXPECT_EQ(b.images, images.at(m.name)) << m.name;
    EXPECT_GE(b.images, 1) << m.name;
    EXPECT_EQ(b.hits.size(), b.retrieved.size()) << m.name;
    ASSERT_EQ(b.request.messages.size(), 2u);
    const Message& user = b.request.messages[1];
    EXPECT_EQ(user.content[1].image, "c0-overview.png") << m.name;
    EXPECT_EQ(user.content.back().text,
              prompts.render(
                  "answer",
                  {{"category", "Chair"}, {"name", "c0"}, {"parts_ct", "3"}, {"last_part", "2"}}))
        << m.name;
  }
  EXPECT_EQ(builder.build({"rag-images", 2}, items[0]).retrieved,
            (std::vector<std::string>{"Chair/c1", "Chair/c2"}));
  EXPECT_THROW(builder.build({"rag-images", 0}, items[0]), std::invalid_argument);
  EXPECT_THROW(builder.build({"few-shot"}, items[0]), std::invalid_argument);
}

// similar-overviews: the overviews of the k most similar items after the target's own, each
// introduced by its item's name, and no manual page.
TEST(MethodRegistry, SimilarOverviewsSendsTheOverviewsOfSimilarItemsAndNoPage) {
  std::vector<Item> items(3);
  for (int i = 0; i < 3; ++i) {
    items[i].category = "Chair";
    items[i].name = "c" + std::to_string(i);
    items[i].parts_ct = 3 + i;
  }
  FakeMaterials materials(items);
  PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  BuiltRequest b = RequestBuilder(prompts, materials).build({"similar-overviews", 2}, items[0]);
  EXPECT_EQ(b.images, 3);
  EXPECT_EQ(b.retrieved, (std::vector<std::string>{"Chair/c1", "Chair/c2"}));
  ASSERT_EQ(b.hits.size(), 2u);
  EXPECT_EQ(b.hits[0].retriever, "clip");
  std::vector<std::string> images, texts;
  for (const ContentPart& p : b.request.messages[1].content)
    (p.is_image() ? images : texts).push_back(p.is_image() ? p.image.string() : p.text);
  EXPECT_EQ(images,
            (std::vector<std::string>{"c0-overview.png", "c1-overview.png", "c2-overview.png"}));
  const std::string all = fmt::format("{}", fmt::join(texts, "\n"));
  EXPECT_NE(all.find("Similar item 2 of 2: the parts overview of Chair c2 (5 parts)"),
            std::string::npos)
      << all;
  EXPECT_THROW(RequestBuilder(prompts, materials).build({"similar-overviews", 0}, items[0]),
               std::invalid_argument);
}

// The retriever's hits reach the built request, one per retrieved item, in its order, with
// their scores and retriever; a method that retrieves nothing has none.
TEST(MethodRegistry, RetrievalHitsCarryScoresInRetrievedOrder) {
  std::vector<Item> items(3);
  for (int i = 0; i < 3; ++i) {
    items[i].category = "Chair";
    items[i].name = "c" + std::to_string(i);
    items[i].parts_ct = 3;
  }
  FakeMaterials materials(items);
  PromptSet prompts = PromptSet::load(PromptSet::default_dir());
  RequestBuilder builder(prompts, materials);
  BuiltRequest rag = builder.build({"rag-images", 2}, items[0]);
  ASSERT_EQ(rag.hits.size(), rag.retrieved.size());
  for (std::size_t i = 0; i < rag.hits.size(); ++i) {
    EXPECT_EQ(rag.hits[i].item->id(), rag.retrieved[i]);
    EXPECT_EQ(rag.hits[i].retriever, "clip");
  }
  EXPECT_DOUBLE_EQ(rag.hits[1].distance, 0.4);
  BuiltRequest cover = builder.build({"cover-page"}, items[0]);
  ASSERT_EQ(cover.hits.size(), 1u);
  EXPECT_DOUBLE_EQ(cover.hits[0].score, 12.5);
  EXPECT_LT(cover.hits[0].distance, 0);
  EXPECT_TRUE(builder.build({"zero-shot"}, items[0]).hits.empty());
  EXPECT_TRUE(builder.build({"oracle"}, items[0]).hits.empty());
}

}  // namespace
}  // namespace rar
