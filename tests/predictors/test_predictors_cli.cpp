// `rar-eval predictors ...` on a hand-made dataset: what a user sees.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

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

// --format json carries numbers as numbers: a reader never parses "0.001" or "5.0".
TEST_F(PredictorsCli, JsonTablesCarryNumbers) {
  const auto sweep = test::rar_eval(args_ + "-q predictors sweep --format json");
  ASSERT_EQ(sweep.exit_code, 0) << sweep.out;
  const auto j = nlohmann::json::parse(sweep.out);
  const auto& rows = j.at("tables").at(0).at("rows");
  ASSERT_FALSE(rows.empty());
  bool saw_default = false;
  for (const auto& r : rows) {
    ASSERT_TRUE(r.at("Threshold").is_number()) << r.dump();
    ASSERT_TRUE(r.at("F1").is_number()) << r.dump();
    EXPECT_GE(r.at("F1").get<double>(), 0.0);
    EXPECT_LE(r.at("F1").get<double>(), 1.0);
    ASSERT_TRUE(r.at("TP").is_number_integer()) << r.dump();
    saw_default |= r.at("Threshold").get<double>() == 0.001;
  }
  EXPECT_TRUE(saw_default) << sweep.out;

  const auto contacts =
      test::rar_eval(args_ + "-q predictors contacts --threshold 0.02 --format json");
  ASSERT_EQ(contacts.exit_code, 0) << contacts.out;
  bool saw_gap = false;
  const auto doc = nlohmann::json::parse(contacts.out);
  for (const auto& r : doc.at("tables").at(0).at("rows")) {
    if (r.at("Pair") != "1-2") continue;
    saw_gap = true;
    ASSERT_TRUE(r.at("Distance (mm*)").is_number()) << r.dump();
    EXPECT_NEAR(r.at("Distance (mm*)").get<double>(), 5.0, 0.05) << r.dump();
  }
  EXPECT_TRUE(saw_gap) << contacts.out;
}

TEST_F(PredictorsCli, BadInputGetsTheDocumentedExitCodes) {
  EXPECT_EQ(test::rar_eval(args_ + "predictors score --methods nope").exit_code, 2);
  EXPECT_EQ(test::rar_eval(args_ + "predictors contacts --threshold 0.5").exit_code, 2);
  EXPECT_EQ(test::rar_eval(args_ + "predictors sweep --items Chair/none").exit_code, 3);
}

}  // namespace
}  // namespace rar
