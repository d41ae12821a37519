// BM25: the tokenizer, scores checked against hand computations, and the paper's
// self-retrieval claim on the real 102 items.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

using Tokens = std::vector<std::string>;

TEST(Bm25Tokenize, LowerCasesAndSplitsOnNonAlphanumerics) {
  EXPECT_EQ(bm25_tokenize("Chair applaro_2"), (Tokens{"chair", "applaro", "2"}));
  EXPECT_EQ(bm25_tokenize("Chair bekvam_3017"), (Tokens{"chair", "bekvam", "3017"}));
  EXPECT_EQ(bm25_tokenize("AA-2126479-2  x4"), (Tokens{"aa", "2126479", "2", "x4"}));
  EXPECT_EQ(bm25_tokenize(""), Tokens{});
  EXPECT_EQ(bm25_tokenize(" ,;- "), Tokens{});
}

TEST(Bm25Tokenize, FoldsAccentsOfProductNames) {
  EXPECT_EQ(bm25_tokenize("APPLARÖ Pöang NORRÅKER"), (Tokens{"applaro", "poang", "norraker"}));
}

// Corpus of the hand computation: d0 "chair applaro" (2 tokens), d1 "chair applaro 2" (3),
// d2 "table lack" (2). N = 3, avgdl = 7/3, k1 = 1.5, b = 0.75.
//   idf(chair) = idf(applaro) = ln(1 + (3 - 2 + .5) / (2 + .5)) = ln 1.6 = 0.470003629...
//   idf(2) = idf(table) = ln(1 + 2.5 / 1.5) = 0.980829253...
//   d0 norm = 1.5 (0.25 + 0.75 * 2 / (7/3)) = 1.339285714; per term 2.5 / (1 + norm)
//   d1 norm = 1.5 (0.25 + 0.75 * 3 / (7/3)) = 1.821428571
class Bm25Hand : public ::testing::Test {
 protected:
  Bm25Index index{{{"chair", "applaro"}, {"chair", "applaro", "2"}, {"table", "lack"}}};
};

TEST_F(Bm25Hand, IdfIsTheNonNegativeForm) {
  EXPECT_NEAR(index.idf("chair"), 0.47000362924573563, 1e-12);
  EXPECT_NEAR(index.idf("lack"), 0.9808292530117263, 1e-12);
  EXPECT_NEAR(index.idf("absent"), 2.0794415416798357, 1e-12);  // ln(1 + 3.5 / 0.5)
}

TEST_F(Bm25Hand, ScoresEqualTheHandComputation) {
  const Tokens q = {"chair", "applaro"};
  EXPECT_NEAR(index.score(q, 0), 1.0045879098382133, 1e-12);  // 2 * .4700036 * 2.5 / 2.3392857
  EXPECT_NEAR(index.score(q, 1), 0.8329178239797846, 1e-12);  // 2 * .4700036 * 2.5 / 2.8214286
  EXPECT_EQ(index.score(q, 2), 0.0);
  // "2" is rarer, so the longer document wins for its own full name.
  EXPECT_NEAR(index.score({"chair", "applaro", "2"}, 1), 1.7020070355091625, 1e-12);
  EXPECT_NEAR(index.score({"table"}, 2), 1.0482144688674937, 1e-12);
}

TEST(Bm25, TermFrequencyQueryRepetitionAndParameters) {
  // d0 "a a b" (3), d1 "b c" (2): N = 2, avgdl = 2.5, idf(a) = ln(1 + 1.5 / 1.5) = ln 2.
  Bm25Index index({{"a", "a", "b"}, {"b", "c"}});
  // tf 2, norm = 1.5 (0.25 + 0.75 * 3 / 2.5) = 1.725: ln2 * 2 * 2.5 / 3.725
  EXPECT_NEAR(index.score({"a"}, 0), 0.9303989000804634, 1e-12);
  EXPECT_NEAR(index.score({"a", "a"}, 0), 1.8607978001609269, 1e-12);  // query terms add up
  // idf(b) with df = N: ln(1 + 0.5 / 2.5) = 0.1823 > 0, where the classic form is negative.
  EXPECT_NEAR(index.idf("b"), 0.1823215567939546, 1e-12);
  // k1 = 1.2, b = 0 (no length normalization): ln2 * 2 * 2.2 / (2 + 1.2)
  Bm25Index flat({{"a", "a", "b"}, {"b", "c"}}, 1.2, 0.0);
  EXPECT_NEAR(flat.score({"a"}, 0), 0.9530773732699247, 1e-12);
  EXPECT_THROW(Bm25Index({}, 1.5, 1.5), std::invalid_argument);
}

TEST(Bm25, RankIsBestFirstWithTiesByDocumentIndex) {
  Bm25Index index({{"x"}, {"y"}, {"x"}});
  const auto ranked = index.rank({"x"});
  ASSERT_EQ(ranked.size(), 3u);
  EXPECT_EQ(ranked[0].first, 0u);
  EXPECT_EQ(ranked[1].first, 2u);
  EXPECT_EQ(ranked[0].second, ranked[1].second);
  EXPECT_EQ(ranked[2].second, 0.0);
}

ItemDocument doc(std::string category, std::string name, int pages,
                 std::vector<std::string> texts = {}) {
  ItemDocument d;
  d.id = category + "/" + name;
  d.category = std::move(category);
  d.name = std::move(name);
  d.page_count = pages;
  d.page_texts = std::move(texts);
  return d;
}

TEST(Bm25Retriever, CoverOrAllPagesAndTextField) {
  const Corpus corpus = {doc("Chair", "applaro", 3, {"APPLARÖ", "2x", "screw"}),
                         doc("Chair", "applaro_2", 2, {"", "screw"}),
                         doc("Table", "lack", 1, {"LACK"})};
  RetrievalOptions o;
  o.pages = PageScope::cover;
  auto cover = make_retriever(corpus, o);
  EXPECT_EQ(cover->describe(), "bm25(field=meta,k1=1.5,b=0.75)");
  const auto hits = cover->retrieve(corpus[0], 5);
  ASSERT_EQ(hits.size(), 2u);  // lack shares no term with "Chair applaro"
  EXPECT_EQ(hits[0].id, "Chair/applaro");
  EXPECT_EQ(hits[0].pages, std::vector<int>{0});
  EXPECT_GT(hits[0].score, hits[1].score);

  o.pages = PageScope::all;
  EXPECT_EQ(make_retriever(corpus, o)->retrieve(corpus[1], 1).at(0).pages,
            (std::vector<int>{0, 1}));

  o.field = Bm25Field::text;  // "Chair applaro" against page text: only applarö's cover
  const auto text_hits = make_retriever(corpus, o)->retrieve(corpus[0], 5);
  ASSERT_EQ(text_hits.size(), 1u);
  EXPECT_EQ(text_hits[0].id, "Chair/applaro");

  Corpus no_text = {doc("Chair", "a", 1), doc("Chair", "b", 1)};
  EXPECT_THROW(make_retriever(no_text, o), DataError);
}

// docs/RETRIEVAL.md: equal scores are ordered by item id, not by corpus order. Two manuals
// with the same text score the same for any query; the lower id comes first either way.
TEST(Bm25Retriever, EqualScoresAreOrderedByIdWhateverTheCorpusOrder) {
  Corpus corpus = {doc("Chair", "q", 1, {"nothing shared"}), doc("Chair", "zeta", 1, {"chair"}),
                   doc("Chair", "alpha", 1, {"chair"})};
  RetrievalOptions o;
  o.field = Bm25Field::text;
  const auto forward = make_retriever(corpus, o)->retrieve(corpus[0], 5);
  ASSERT_EQ(forward.size(), 2u);
  EXPECT_EQ(forward[0].score, forward[1].score);
  EXPECT_EQ(forward[0].id, "Chair/alpha");
  EXPECT_EQ(forward[1].id, "Chair/zeta");
  std::reverse(corpus.begin(), corpus.end());
  const auto backward = make_retriever(corpus, o)->retrieve(corpus[2], 5);
  ASSERT_EQ(backward.size(), 2u);
  EXPECT_EQ(backward[0].id, "Chair/alpha");
  EXPECT_EQ(backward[1].id, "Chair/zeta");
}

// Page counts for BM25 on names come from the page manifests, never from the PDFs: the
// "manuals" here are not PDFs at all, so any attempt to open one would fail.
class ManifestPageCounts : public ::testing::Test {
 protected:
  void SetUp() override {
    item.category = "Chair";
    item.name = "x";
    for (int k = 0; k < 2; ++k) {
      item.assets.manuals.push_back(dir.path() / (std::to_string(k) + ".pdf"));
      write_file_atomic(item.assets.manuals.back(), "not a PDF " + std::to_string(k));
    }
  }
  // A page cache entry as the assets stage writes it (docs/FORMATS.md), for manual k, with
  // `pages` pages whose text is "m<k> p<page>".
  std::filesystem::path write_manifest(int k, int pages) {
    const std::string sha = sha256_file(item.assets.manuals[k]);
    const auto dir = work() / "pages" / (sha.substr(0, 16) + "-100dpi-png");
    nlohmann::json list = nlohmann::json::array();
    for (int p = 0; p < pages; ++p) {
      const std::string stem = "page-00" + std::to_string(p + 1);
      write_file_atomic(dir / (stem + ".png"), "not a PNG either");
      write_file_atomic(dir / (stem + ".txt"), "m" + std::to_string(k) + " p" + std::to_string(p));
      list.push_back({{"page", p},
                      {"image", stem + ".png"},
                      {"text", stem + ".txt"},
                      {"width", 10},
                      {"height", 14}});
    }
    write_file_atomic(dir / "manifest.json",
                      nlohmann::json{{"version", 1}, {"pdf_sha256", sha}, {"pages", list}}.dump());
    return dir;
  }
  int count() { return manifest_page_counts({&item}, work()).at(0); }
  std::filesystem::path work() const { return dir.path() / "work"; }

  test::TempDir dir;
  Item item;
};

TEST_F(ManifestPageCounts, SumsTheManifestsOfEveryManualOrIsUnknown) {
  EXPECT_EQ(count(), ItemDocument::kUnknownPageCount);  // nothing prepared
  write_manifest(0, 3);
  EXPECT_EQ(count(), ItemDocument::kUnknownPageCount);  // 1.pdf still has no manifest
  write_manifest(1, 2);
  EXPECT_EQ(count(), 5);
  EXPECT_EQ(manifest_page_counts({&item}, {}).at(0), ItemDocument::kUnknownPageCount);
  EXPECT_EQ(item_document(item).page_count, ItemDocument::kUnknownPageCount);
}

TEST_F(ManifestPageCounts, PreparedPagesAreReadFromTheCacheWithoutOpeningPdfs) {
  EXPECT_FALSE(prepared_manual_pages({&item}, work(), 100).at(0));
  const auto dir0 = write_manifest(0, 2);
  EXPECT_FALSE(prepared_manual_pages({&item}, work(), 100).at(0));  // 1.pdf not prepared
  write_manifest(1, 1);
  const auto pages = prepared_manual_pages({&item}, work(), 100).at(0);
  ASSERT_TRUE(pages);
  EXPECT_EQ(pages->item, "Chair/x");
  ASSERT_EQ(pages->pages.size(), 3u);
  EXPECT_EQ(pages->cover()->image, dir0 / "page-001.png");
  EXPECT_EQ(pages->pages[2].text, "m1 p0");
  EXPECT_EQ(pages->pages[2].index, 2);
  EXPECT_EQ(pages->pages[2].manual, 1);
  EXPECT_EQ(pages->cached, 3);
  const ItemDocument d = item_document(item, &*pages);
  EXPECT_EQ(d.page_count, 3);
  EXPECT_EQ(d.page_texts, (std::vector<std::string>{"m0 p0", "m0 p1", "m1 p0"}));
  // Another DPI is not prepared; a missing page image makes the entry incomplete.
  EXPECT_FALSE(prepared_manual_pages({&item}, work(), 150).at(0));
  std::filesystem::remove(dir0 / "page-002.png");
  EXPECT_FALSE(prepared_manual_pages({&item}, work(), 100).at(0));
}

TEST_F(ManifestPageCounts, ManualHashesAreCachedUntilTheFileChanges) {
  write_manifest(0, 3);
  write_manifest(1, 2);
  ASSERT_EQ(count(), 5);
  const auto cache = work() / "file-hashes.json";
  ASSERT_TRUE(std::filesystem::exists(cache));
  // A wrong hash in the cache is believed while the file is unchanged (it was not read
  // again), so the manual's manifest is not found...
  const std::string sha = sha256_file(item.assets.manuals[1]);
  std::string text = read_file(cache);
  ASSERT_NE(text.find(sha), std::string::npos);
  text.replace(text.find(sha), sha.size(), std::string(64, 'f'));
  write_file_atomic(cache, text);
  EXPECT_EQ(count(), ItemDocument::kUnknownPageCount);
  // ...and ignored once the file's mtime changes: it is hashed again.
  const auto t = std::filesystem::last_write_time(item.assets.manuals[1]);
  std::filesystem::last_write_time(item.assets.manuals[1], t + std::chrono::seconds(1));
  EXPECT_EQ(count(), 5);
}

// The paper: indexing "Category name" and querying it finds the item itself ("perfect
// precision"). Checked on every real item: the item is first and strictly ahead of the
// runner-up (no tie it would win only by id order).
TEST(Bm25RealData, MetaQueryRanksEveryItemFirst) {
  RAR_REQUIRE_REAL_DATA(root);
  const Dataset ds = Dataset::load(root);
  Corpus corpus;
  for (const Item& it : ds.items()) corpus.push_back(doc(it.category, it.name, 1));
  ASSERT_EQ(corpus.size(), 102u);
  auto bm25 = make_retriever(corpus, RetrievalOptions{});
  int first = 0, strict = 0;
  for (const ItemDocument& target : corpus) {
    const auto hits = bm25->retrieve(target, 2);
    ASSERT_FALSE(hits.empty()) << target.id;
    const bool is_first = hits[0].id == target.id;
    const bool is_strict = is_first && (hits.size() < 2 || hits[0].score > hits[1].score);
    first += is_first;
    strict += is_strict;
    EXPECT_TRUE(is_strict) << target.id << " -> " << hits[0].id << " " << hits[0].score
                           << (hits.size() > 1
                                   ? " / " + hits[1].id + " " + std::to_string(hits[1].score)
                                   : "");
  }
  std::cout << "[ self-retrieval ] " << first << "/102 first, " << strict
            << "/102 strictly ahead of the runner-up\n";
}

}  // namespace
}  // namespace rar
