// `rar-eval predictors ...` on a hand-made dataset: what a user sees.
#include <gtest/gtest.h>

#include "mesh_fixture.hpp"
#include "support.hpp"

namespace rar {
namespace {

using test::box_obj;

class PredictorsCli : public ::testing::Test {
 protected:
  void SetUp() override {
    test::FixtureItem it;
    it.name = "pair";
    // 0-1 touch; 2 is 5 mm from 1; the truth says 0-1 and 0-2 (0-2 is 105 mm apart).
    it.parts = {{box_obj({0, 0, 0}, {.1, .1, .1})},
                {box_obj({.1, 0, 0}, {.2, .1, .1})},
                {box_obj({.205, 0, 0}, {.3, .1, .1})}};
    it.connections = {{0, 1}, {0, 2}};
    test::write_dataset(dir_.path() / "data", {it});
    args_ = "--data '" + (dir_.path() / "data").string() + "' --work '" +
            (dir_.path() / "work").string() + "' ";
  }
  test::TempDir dir_;
  std::string args_;
};

TEST_F(PredictorsCli, ContactsListsBothKindsOfDisagreement) {
  // Diagonal ~ .33 m: 5 mm is 1.5 % of it.
  const auto r = test::rar_eval(args_ + "predictors contacts --threshold 0.02 --format csv");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("Chair/pair"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("0-2"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("truth, far"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1-2"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("close, not truth"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("5.0"), std::string::npos) << "the gap in mm: " << r.out;
  EXPECT_TRUE(std::filesystem::exists(dir_.path() / "work" / "contacts"));
}

TEST_F(PredictorsCli, SweepAndScoreRun) {
  const auto sweep = test::rar_eval(args_ + "predictors sweep --format csv");
  ASSERT_EQ(sweep.exit_code, 0) << sweep.out;
  EXPECT_NE(sweep.out.find("0.001"), std::string::npos) << sweep.out;
  const auto score =
      test::rar_eval(args_ + "predictors score --methods geometric,complete --format md");
  ASSERT_EQ(score.exit_code, 0) << score.out;
  EXPECT_NE(score.out.find("| geometric |"), std::string::npos) << score.out;
}

TEST_F(PredictorsCli, BadInputGetsTheDocumentedExitCodes) {
  EXPECT_EQ(test::rar_eval(args_ + "predictors score --methods nope").exit_code, 2);
  EXPECT_EQ(test::rar_eval(args_ + "predictors contacts --threshold 0.5").exit_code, 2);
  EXPECT_EQ(test::rar_eval(args_ + "predictors sweep --items Chair/none").exit_code, 3);
}

}  // namespace
}  // namespace rar
