// Similar-item retrieval over FAISS, driven by the weights-free thumbnail embedder on
// synthetic images whose nearest neighbours are known by construction.
#include <gtest/gtest.h>

#include <algorithm>

#include "rar/dataset.hpp"
#include "rar/image.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"
#include "retrieval/internal.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;

// A 200 x 280 grey page with a filled rectangle; moving the rectangle a little gives a
// near neighbour, moving it far gives a distant one.
fs::path page(const fs::path& dir, const std::string& file, int x, int y, int w = 60, int h = 80) {
  Image img;
  img.width = 200;
  img.height = 280;
  img.channels = 3;
  img.data.assign(200 * 280 * 3, 255);
  for (int r = std::max(0, y); r < std::min(280, y + h); ++r)
    for (int c = std::max(0, x); c < std::min(200, x + w); ++c)
      std::fill_n(img.data.begin() + (r * 200 + c) * 3, 3, 0);
  const fs::path p = dir / file;
  write_png(p, img);
  return p;
}

ItemDocument doc(const std::string& category, const std::string& name, fs::path cover,
                 int pages = 3) {
  ItemDocument d;
  d.id = category + "/" + name;
  d.category = category;
  d.name = name;
  d.page_count = pages;
  d.cover_image = std::move(cover);
  return d;
}

std::vector<std::string> ids(const std::vector<RetrievedItem>& hits) {
  std::vector<std::string> out;
  for (const auto& h : hits) out.push_back(h.id);
  return out;
}

class FaissThumbnail : public ::testing::Test {
 protected:
  void SetUp() override {
    const fs::path& d = tmp.path();
    // Chair: c_target at (20,20); c_near slightly moved; c_far at the opposite corner.
    corpus = {doc("Chair", "c_target", page(d, "t.png", 20, 20)),
              doc("Chair", "c_near", page(d, "n.png", 26, 24)),
              doc("Chair", "c_far", page(d, "f.png", 120, 180)),
              // Table: one identical to the target's cover, one far.
              doc("Table", "t_same", page(d, "s.png", 20, 20)),
              doc("Table", "t_far", page(d, "g.png", 110, 170, 80, 100))};
    target = corpus[0];
    target.overview_image = page(d, "overview.png", 20, 20);  // looks like its own cover
    options.method = "thumbnail";
    options.query = RagQuery::overview;
  }
  test::TempDir tmp;
  Corpus corpus;
  ItemDocument target;
  RetrievalOptions options;
};

TEST_F(FaissThumbnail, WithinCategoryExcludesTheTargetAndStopsAtTheCategorySize) {
  auto r = make_retriever(corpus, options);
  const auto hits = r->retrieve(target, 10);  // k larger than the other chairs
  EXPECT_EQ(ids(hits), (std::vector<std::string>{"Chair/c_near", "Chair/c_far"}));
  ASSERT_EQ(hits.size(), 2u);
  EXPECT_LT(hits[0].distance, hits[1].distance);
  EXPECT_NEAR(hits[0].score, 1.0 - hits[0].distance / 2, 1e-9);
  EXPECT_EQ(hits[0].pages, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(ids(r->retrieve(target, 1)), std::vector<std::string>{"Chair/c_near"});
  EXPECT_TRUE(r->retrieve(target, 0).empty());
}

TEST_F(FaissThumbnail, CrossCategoryFindsTheIdenticalCoverButNeverTheTarget) {
  options.filter = CategoryFilter::cross;
  options.pages = PageScope::cover;
  const auto hits = make_retriever(corpus, options)->retrieve(target, 3);
  EXPECT_EQ(ids(hits), (std::vector<std::string>{"Table/t_same", "Chair/c_near", "Chair/c_far"}));
  EXPECT_NEAR(hits.at(0).distance, 0.0, 1e-6);
  EXPECT_EQ(hits[0].pages, std::vector<int>{0});
}

TEST_F(FaissThumbnail, TiesAreOrderedByIdWhateverTheCorpusOrder) {
  // Two more chairs with covers identical to each other: equal distances.
  corpus.push_back(doc("Chair", "c_twin_b", page(tmp.path(), "tb.png", 60, 60)));
  corpus.push_back(doc("Chair", "c_twin_a", page(tmp.path(), "ta.png", 60, 60)));
  ItemDocument q = target;
  q.overview_image = page(tmp.path(), "q.png", 60, 60);
  const auto forward = make_retriever(corpus, options)->retrieve(q, 2);
  std::reverse(corpus.begin(), corpus.end());
  const auto backward = make_retriever(corpus, options)->retrieve(q, 2);
  EXPECT_EQ(ids(forward), (std::vector<std::string>{"Chair/c_twin_a", "Chair/c_twin_b"}));
  EXPECT_EQ(ids(backward), ids(forward));
  EXPECT_EQ(forward[0].distance, forward[1].distance);
}

TEST_F(FaissThumbnail, IndexIsSavedAndRebuiltOnlyWhenACoverTheItemSetOrTheEmbedderChanges) {
  options.work_dir = tmp.path() / "work";
  auto listing = [&] {
    std::map<std::string, fs::file_time_type> files;
    for (const auto& e : fs::directory_iterator(options.work_dir / "retrieval"))
      if (e.path().extension() == ".faiss") files[e.path().filename()] = e.last_write_time();
    return files;
  };
  const auto first = ids(make_retriever(corpus, options)->retrieve(target, 2));
  const auto once = listing();
  ASSERT_EQ(once.size(), 1u);
  EXPECT_TRUE(fs::exists(options.work_dir / "retrieval" / (once.begin()->first + ".json")));
  EXPECT_EQ(ids(make_retriever(corpus, options)->retrieve(target, 2)), first);
  EXPECT_EQ(listing(), once);  // loaded, not rewritten
  // Move c_far's rectangle right next to the target: a new index, a new answer.
  page(tmp.path(), "f.png", 21, 21);
  const auto changed = ids(make_retriever(corpus, options)->retrieve(target, 2));
  EXPECT_EQ(listing().size(), 2u);
  EXPECT_EQ(changed, (std::vector<std::string>{"Chair/c_far", "Chair/c_near"}));

  // Another item set: a new key (one item fewer), and the full set again finds its index.
  Corpus fewer(corpus.begin(), corpus.end() - 1);
  EXPECT_EQ(ids(make_retriever(fewer, options)->retrieve(target, 2)), changed);
  EXPECT_EQ(listing().size(), 3u);
  const auto three = listing();
  make_retriever(corpus, options)->retrieve(target, 2);
  EXPECT_EQ(listing(), three);  // loaded, not rewritten
  // Another embedder (the thumbnail's side is in its fingerprint, as CLIP's checkpoint
  // hash is in CLIP's): a new key.
  options.thumbnail_side = 8;
  make_retriever(corpus, options)->retrieve(target, 2);
  EXPECT_EQ(listing().size(), 4u);
  options.thumbnail_side = 16;
  make_retriever(corpus, options)->retrieve(target, 2);
  EXPECT_EQ(listing().size(), 4u);
}

TEST_F(FaissThumbnail, ErrorsForWhatTheQueryLacks) {
  ItemDocument no_overview = target;
  no_overview.overview_image.clear();
  auto r = make_retriever(corpus, options);
  try {
    r->retrieve(no_overview, 3);
    FAIL();
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("Chair/c_target"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("overview_image"), std::string::npos);
  }
  options.query = RagQuery::text;
  options.query_template = "A {{category}} assembly manual cover page";
  EXPECT_THROW(make_retriever(corpus, options), std::invalid_argument);  // no text encoder
  options.method = "nope";
  EXPECT_THROW(make_retriever(corpus, options), std::invalid_argument);
}

TEST_F(FaissThumbnail, ItemsWithoutACoverAreLeftOutNotFatal) {
  corpus.push_back(doc("Chair", "c_nocover", tmp.path() / "missing.png"));
  const auto hits = make_retriever(corpus, options)->retrieve(target, 10);
  EXPECT_EQ(ids(hits), (std::vector<std::string>{"Chair/c_near", "Chair/c_far"}));
}

// An embedder with a text encoder that counts its calls: images as thumbnails, a text as
// a constant vector of its length.
class CountingEmbedder : public Embedder {
 public:
  explicit CountingEmbedder(int* text_calls)
      : thumb_(make_thumbnail_embedder()), calls_(text_calls) {}
  std::string name() const override { return "counting"; }
  std::string fingerprint() const override { return "counting-" + thumb_->fingerprint(); }
  int dim() const override { return thumb_->dim(); }
  std::vector<std::vector<float>> embed_images(
      const std::vector<std::filesystem::path>& images) const override {
    return thumb_->embed_images(images);
  }
  bool supports_text() const override { return true; }
  std::vector<std::vector<float>> embed_texts(
      const std::vector<std::string>& texts) const override {
    *calls_ += static_cast<int>(texts.size());
    std::vector<std::vector<float>> out;
    for (const std::string& t : texts)
      out.emplace_back(static_cast<std::size_t>(dim()), static_cast<float>(t.size()));
    return out;
  }

 private:
  std::unique_ptr<Embedder> thumb_;
  int* calls_;
};

// The text query names the category, so targets of one category share one embedding: the
// text encoder runs once per distinct query text, not once per target.
TEST_F(FaissThumbnail, TextQueriesAreEmbeddedOncePerDistinctText) {
  int calls = 0;
  options.query = RagQuery::text;
  options.query_template = "A {{category}} assembly manual cover page";
  auto r = make_faiss_retriever(corpus, options, std::make_unique<CountingEmbedder>(&calls));
  const int after_build = calls;
  for (const ItemDocument& d : corpus) r->retrieve(d, 2);  // 3 chairs, 2 tables
  for (const ItemDocument& d : corpus) r->retrieve(d, 2);
  EXPECT_EQ(calls - after_build, 2);  // "A Chair ..." and "A Table ..."
}

// The registry is the list of retrievers: the CLI's choices and make_retriever's dispatch.
TEST(RetrieverRegistry, NamesKindsAndUnknownNames) {
  EXPECT_EQ(retriever_names(), (std::vector<std::string>{"bm25", "clip", "thumbnail"}));
  EXPECT_EQ(retriever_names(true), (std::vector<std::string>{"clip", "thumbnail"}));
  EXPECT_TRUE(find_retriever("clip")->needs_weights);
  EXPECT_FALSE(find_retriever("thumbnail")->needs_weights);
  EXPECT_FALSE(find_retriever("bm25")->examples);
  EXPECT_EQ(find_retriever("dense"), nullptr);
  RetrievalOptions o;
  o.method = "dense";
  try {
    make_retriever({}, o);
    ADD_FAILURE() << "no error for an unknown retriever";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("bm25 | clip | thumbnail"), std::string::npos) << e.what();
  }
}

TEST(Thumbnail, IsMeanCentredGreyAndNamedAsNotClip) {
  test::TempDir tmp;
  const fs::path p = page(tmp.path(), "p.png", 0, 0, 100, 280);  // left half black
  auto e = make_thumbnail_embedder(4);
  EXPECT_EQ(e->name(), "thumbnail");
  EXPECT_FALSE(e->supports_text());
  const auto v = e->embed_images({p}).at(0);
  ASSERT_EQ(v.size(), 16u);
  EXPECT_NEAR(v[0], -0.5, 1e-6);  // black minus the mean grey 0.5
  EXPECT_NEAR(v[3], 0.5, 1e-6);
  EXPECT_THROW(e->embed_images({tmp.path() / "none.png"}), DataError);
}

TEST(QueryTemplate, FillsCategoryAndName) {
  ItemDocument d;
  d.category = "Chair";
  d.name = "applaro";
  EXPECT_EQ(fill_query_template("A {{category}} assembly manual cover page\n", d),
            "A Chair assembly manual cover page");
  EXPECT_EQ(fill_query_template("{{name}} of {{category}} {x}", d), "applaro of Chair {x}");
  d.name = R"(a "b" & <c>)";  // plain text, not HTML-escaped
  EXPECT_EQ(fill_query_template("{{name}}", d), R"(a "b" & <c>)");
  // The shipped template is the paper's query.
  EXPECT_EQ(fill_query_template(read_file(default_clip_query_template_path()), d),
            "A Chair assembly manual cover page");
}

TEST(QueryTemplate, UnknownPlaceholderIsAnErrorNamingIt) {
  ItemDocument d;
  try {
    fill_query_template("A {{colour}} {{category}}", d, "my-query.txt");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "my-query.txt: no value for {{colour}}");
  }
  // make_retriever checks the template before it embeds anything.
  RetrievalOptions o;
  o.method = "clip";
  o.query = RagQuery::text;
  o.query_template = "A {{colour}} cover page";
  try {
    make_retriever({}, o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("no value for {{colour}}"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--query-template"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rar
