// CLIP tokenizer: ids worked out from the algorithm and the merges file. An id is the
// vocabulary position: 0..255 byte symbols (printable bytes '!'..'~' first, so '!' = 0 and
// 'a' = 64), 256..511 the same with "</w>", then 512 + rank of each merge, where a merge
// on line L of the file (line 1 is the header) has rank L - 2.
#include <gtest/gtest.h>

#include "rar/retrieval.hpp"
#include "retrieval_support.hpp"

namespace rar {
namespace {

using Ids = std::vector<int>;

class ClipTokenizerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RAR_REQUIRE_CLIP_VOCAB(vocab);
    tok = std::make_unique<ClipTokenizer>(ClipTokenizer::load(vocab));
  }
  std::unique_ptr<ClipTokenizer> tok;
};

TEST_F(ClipTokenizerTest, ReferenceExample) {
  EXPECT_EQ(tok->encode("a diagram"), (Ids{320, 22697}));
  const auto t = tok->tokenize("a diagram");
  ASSERT_EQ(t.size(), 77u);
  EXPECT_EQ((std::vector<std::int64_t>(t.begin(), t.begin() + 5)),
            (std::vector<std::int64_t>{49406, 320, 22697, 49407, 0}));
  EXPECT_EQ(t.back(), 0);
}

TEST_F(ClipTokenizerTest, SingleSymbolsComeFromTheByteTable) {
  EXPECT_EQ(tok->encode("a"), Ids{320});  // 256 + 64: "a</w>"
  EXPECT_EQ(tok->encode("!"), Ids{256});  // 256 + 0
  // Digits are one token each: '0' = 256 + 15, '2' = 256 + 17, '4' = 256 + 19.
  EXPECT_EQ(tok->encode("2024"), (Ids{273, 271, 273, 275}));
}

TEST_F(ClipTokenizerTest, MergesAppliedByRank) {
  // photo: "pho to</w>" on line 615 -> 1125; of: "o f</w>" line 29 -> 539;
  // cat: "c at</w>" line 1858 -> 2368.
  EXPECT_EQ(tok->encode("a photo of a cat"), (Ids{320, 1125, 539, 320, 2368}));
  // "!!": "! !</w>" line 238 -> 748.
  EXPECT_EQ(tok->encode("!!"), Ids{748});
  // don't -> "don" + "'t": "o n</w>" (rank 13) merges before "d o" (127), then
  // "d on</w>" line 337 -> 847; "' t</w>" line 203 -> 713.
  EXPECT_EQ(tok->encode("don't"), (Ids{847, 713}));
}

TEST_F(ClipTokenizerTest, CleaningLowerCasesUnescapesAndCollapsesSpace) {
  EXPECT_EQ(tok->encode("  A \t\n DIAGRAM  "), (Ids{320, 22697}));
  // &lt;b&gt; -> "<b>" -> "<" (256 + 27), "b" (256 + 65), ">" (256 + 29)
  EXPECT_EQ(tok->encode("&lt;b&gt;"), (Ids{283, 321, 285}));
  EXPECT_EQ(tok->encode("&amp;amp;"), Ids{261});  // unescaped twice, like the reference
  EXPECT_EQ(tok->encode(""), Ids{});
}

TEST_F(ClipTokenizerTest, UnicodeBytesAndSpecialTokens) {
  // "ö" is bytes C3 B6, both printable Latin-1: symbols "Ã", "¶</w>"; "Ã ¶</w>" is on
  // line 36913 -> 37423.
  EXPECT_EQ(tok->encode("ö"), Ids{37423});
  EXPECT_EQ(tok->encode("Ö"), Ids{37423});  // lower-cased first
  EXPECT_EQ(tok->encode("a <|endoftext|>"), (Ids{320, 49407}));
  EXPECT_EQ(tok->decode(tok->encode("a photo of a cat")), "a photo of a cat ");
}

TEST_F(ClipTokenizerTest, TruncatesToContextKeepingTheEndToken) {
  std::string text;
  for (int i = 0; i < 100; ++i) text += "a ";
  const auto t = tok->tokenize(text);
  ASSERT_EQ(t.size(), 77u);
  EXPECT_EQ(t.front(), ClipTokenizer::kStartOfText);
  EXPECT_EQ(t.back(), ClipTokenizer::kEndOfText);
  for (std::size_t i = 1; i + 1 < t.size(); ++i) EXPECT_EQ(t[i], 320) << i;
}

TEST(ClipTokenizerLoad, ErrorsNameTheFile) {
  try {
    ClipTokenizer::load("/nonexistent/vocab.txt.gz");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/vocab.txt.gz"), std::string::npos);
  }
  test::TempDir dir;
  const auto bad = dir.path() / "short.txt.gz";
  ASSERT_EQ(test::run_command("printf '#version: 0.2\\na b\\n' | gzip > '" + bad.string() + "'")
                .exit_code,
            0);
  try {
    ClipTokenizer::load(bad);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("has 1 merges"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rar
