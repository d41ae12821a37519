// rar-eval tokenize and rar-eval retrieve, run as a user would.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "retrieval_support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::rar_eval;

TEST(TokenizeCommand, PrintsIdsPerTextWithoutStartAndEnd) {
  RAR_REQUIRE_CLIP_VOCAB(vocab);
  const auto r =
      rar_eval("tokenize --clip-vocab '" + vocab.string() + "' 'a diagram' 'a photo of a cat' ''");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_EQ(r.out, "[320,22697]\n[320,1125,539,320,2368]\n[]\n");
}

TEST(TokenizeCommand, MissingVocabularyNamesFileAndFlag) {
  const auto r = rar_eval("tokenize --clip-vocab /nonexistent/v.gz 'a'");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("/nonexistent/v.gz"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--clip-vocab"), std::string::npos) << r.out;
}

TEST(RetrieveCommand, Bm25FindsTheItemsOwnManualAsJson) {
  RAR_REQUIRE_REAL_DATA(root);
  test::TempDir tmp;
  const auto r = rar_eval("--data '" + root.string() + "' --work '" + tmp.path().string() +
                          "' -q retrieve --items Chair/applaro,Chair/applaro_2 --pages cover "
                          "-k 2 --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["version"], 1);
  ASSERT_EQ(j["results"].size(), 2u);
  for (int i = 0; i < 2; ++i) {
    const auto& res = j["results"][i];
    EXPECT_EQ(res["method"], "bm25(field=meta,k1=1.5,b=0.75)");
    ASSERT_EQ(res["retrieved"].size(), 2u);
    EXPECT_EQ(res["retrieved"][0]["item"], res["item"]);  // its own manual first
    EXPECT_TRUE(res["retrieved"][0]["pages"].is_null());  // never prepared: count unknown
    EXPECT_GT(res["retrieved"][0]["score"].get<double>(),
              res["retrieved"][1]["score"].get<double>());
  }
  EXPECT_EQ(j["results"][1]["query"], "Chair applaro_2");
  // Nothing was rendered for BM25 on names.
  EXPECT_FALSE(fs::exists(tmp.path() / "pages"));

  // Once the pages are prepared (here by the text field), the page counts come from their
  // manifests.
  const std::string base = "--data '" + root.string() + "' --work '" + tmp.path().string() +
                           "' -q retrieve --items Chair/applaro --corpus Chair/applaro,"
                           "Chair/applaro_2 -k 1 --json";
  const auto text = rar_eval(base + " --field text");
  ASSERT_EQ(text.exit_code, 0) << text.out;
  const auto text_pages = nlohmann::json::parse(text.out)["results"][0]["retrieved"][0]["pages"];
  ASSERT_FALSE(text_pages.empty());
  const auto meta = rar_eval(base);
  ASSERT_EQ(meta.exit_code, 0) << meta.out;
  EXPECT_EQ(nlohmann::json::parse(meta.out)["results"][0]["retrieved"][0]["pages"], text_pages);
  EXPECT_TRUE(fs::exists(tmp.path() / "file-hashes.json"));
}

TEST(RetrieveCommand, ThumbnailOverviewRetrievesSimilarItemsNeverTheTarget) {
  RAR_REQUIRE_REAL_DATA(root);
  test::TempDir tmp;
  const std::string args = "--data '" + root.string() + "' --work '" + tmp.path().string() +
                           "' -q retrieve --items Bench/applaro --method thumbnail "
                           "--rag-query overview --corpus Bench/applaro,Bench/sjalland,"
                           "Bench/hemnes,Chair/applaro -k 5 --json";
  const auto r = rar_eval(args);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const auto res = nlohmann::json::parse(r.out)["results"][0];
  EXPECT_EQ(res["method"], "thumbnail-faiss(query=overview,filter=within,indexed=4)");
  ASSERT_EQ(res["retrieved"].size(), 2u);  // the other two benches: within category, k > size
  for (const auto& h : res["retrieved"]) {
    EXPECT_NE(h["item"], "Bench/applaro");
    EXPECT_EQ(h["item"].get<std::string>().rfind("Bench/", 0), 0u);
    EXPECT_EQ(h["pages"].size(), 8u);  // all pages of an 8-page manual
    EXPECT_GE(h["distance"].get<double>(), 0.0);
  }
  // Same inputs: the saved index is reused and the answer is the same.
  const auto again = rar_eval(args);
  ASSERT_EQ(again.exit_code, 0) << again.out;
  EXPECT_EQ(nlohmann::json::parse(again.out)["results"][0], res);
  int indexes = 0;
  for (const auto& e : fs::directory_iterator(tmp.path() / "retrieval"))
    indexes += e.path().extension() == ".faiss";
  EXPECT_EQ(indexes, 1);
}

TEST(RetrieveCommand, ErrorsAndExitCodes) {
  RAR_REQUIRE_REAL_DATA(root);
  test::TempDir tmp;
  const std::string base =
      "--data '" + root.string() + "' --work '" + tmp.path().string() + "' retrieve ";
  auto r = rar_eval(base + "--items Chair/nope");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("Chair/nope"), std::string::npos) << r.out;

  r = rar_eval(base +
               "--items Bench/applaro --corpus Bench/applaro,Bench/sjalland "
               "--method thumbnail --rag-query text");
  EXPECT_EQ(r.exit_code, 2) << r.out;  // the thumbnail embedder has no text encoder
  EXPECT_NE(r.out.find("--rag-query overview"), std::string::npos) << r.out;

  r = rar_eval(base +
               "--items Bench/applaro --corpus Bench/applaro,Bench/sjalland "
               "--method clip --clip-model '" +
               (tmp.path() / "none.pt").string() + "'");
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_NE(r.out.find("none.pt does not exist"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--clip-model"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("tools/fetch-clip.sh"), std::string::npos) << r.out;

  r = rar_eval(base + "--items Bench/applaro --method nope");
  EXPECT_EQ(r.exit_code, 2) << r.out;
}

}  // namespace
}  // namespace rar
