// The request builder on real items with the real assets and retrieval stages: the same
// baseline and instruction for every method, and only the retrieved material differing.
#include "rar/methods.hpp"

#include <gtest/gtest.h>

#include <set>

#include "rar/runner.hpp"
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
  void SetUp() override {
    RAR_REQUIRE_REAL_DATA(dir);
    ds = std::make_unique<Dataset>(Dataset::load(dir));
    MaterialOptions mo;
    mo.work_dir = RAR_TEST_WORK_DIR;  // shared by the suites: renders are content-addressed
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
  const Item& item = *ds->find("Bench/applaro");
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
  EXPECT_EQ(built["full-manual"].retrieved, std::vector<std::string>{"Bench/applaro"});

  const BuiltRequest& rag = built["rag-images"];
  ASSERT_EQ(rag.retrieved.size(), 2u);
  int rag_pages = 1;
  for (const std::string& id : rag.retrieved) {
    EXPECT_NE(id, item.id());
    EXPECT_EQ(id.rfind("Bench/", 0), 0u) << id;
    const Item* other = ds->find(id);
    rag_pages += static_cast<int>(materials->manual_pages(*other).size());
    EXPECT_NE(all_text(rag.request.messages[1]).find("Bench " + other->name), std::string::npos)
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
  EXPECT_NE(baseline.find("Bench"), std::string::npos);
  EXPECT_NE(baseline.find("applaro"), std::string::npos);
  EXPECT_NE(baseline.find("part_3"), std::string::npos);  // 4 parts: part_0 .. part_3
  EXPECT_NE(base.messages[0].content[0].text.find("parts overview"), std::string::npos);

  // Only the oracle carries the truth.
  std::string truth = R"({"connections":[{"part1":0,"part2":2})";
  EXPECT_NE(all_text(built["oracle"].request.messages[1]).find(truth), std::string::npos);
  EXPECT_EQ(all_text(built["full-manual"].request.messages[1]).find(truth), std::string::npos);
}

TEST_F(MethodsTest, CrossCategoryRetrievalMayLeaveTheCategory) {
  const Item& item = *ds->find("Bench/applaro");
  RequestBuilder builder(*prompts, *materials);
  BuiltRequest within = builder.build({"rag-images", 5, RetrievalScope::kWithin}, item);
  BuiltRequest cross = builder.build({"rag-images", 5, RetrievalScope::kCross}, item);
  for (const std::string& id : within.retrieved) EXPECT_EQ(id.rfind("Bench/", 0), 0u) << id;
  for (const std::string& id : cross.retrieved) EXPECT_NE(id, item.id());
  EXPECT_EQ(cross.retrieved.size(), 5u);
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
  EXPECT_EQ(p.digest().size(), 64u);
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
  EXPECT_EQ((MethodConfig{"rag-images", 5, RetrievalScope::kCross}).id(), "rag-images/k=5/cross");
  EXPECT_THROW(parse_retrieval_scope("everywhere"), std::invalid_argument);
}

}  // namespace
}  // namespace rar
