// `rar-eval trees` and `rar-eval dataset equivalence` through the binary: the scorer against
// the plain script tests/tree/tree_reference.py on Manual2Skill's published trees, item by
// item; the ground truth as a published directory scores 1 everywhere; usage and data errors.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "rar/dataset.hpp"
#include "support.hpp"

namespace rar {
namespace {
using nlohmann::json;

// Manual2Skill's published trees: $RAR_MANUAL2SKILL, else ../shared/manual2skill beside the
// source dir. Empty when absent.
std::filesystem::path manual2skill_dir() {
  if (const char* env = std::getenv("RAR_MANUAL2SKILL"); env && *env) return env;
  const auto p = std::filesystem::path(RAR_SOURCE_DIR).parent_path() / "shared" / "manual2skill";
  return std::filesystem::exists(p / "default_gpt4o") ? p : std::filesystem::path{};
}

json read_json(const std::filesystem::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

const json& row(const json& doc, const std::string& label) {
  for (const auto& r : doc.at("rows"))
    if (r.at("label") == label) return r;
  throw std::runtime_error("no row " + label);
}

// Scores Manual2Skill's trees and two floors with `rar-eval trees` (extra flags `flags`) and
// checks every item's every metric against tree_reference.py, given the classes rar-eval
// used. Returns the number of figures compared and, through *invalid, the invalid trees.
int check_against_script(const std::filesystem::path& data, const std::filesystem::path& m2s,
                         const std::string& flags, int* invalid) {
  test::TempDir tmp;
  const auto out = tmp.path() / "trees.json";
  const auto r =
      test::rar_eval("--data '" + data.string() + "' --work '" + (tmp.path() / "work").string() +
                     "' trees --floors flat,chain,connections --resamples 50 "
                     "--published 'manual2skill=" +
                     (m2s / "default_gpt4o").string() + "' --json '" + out.string() + "' " + flags);
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("manual2skill (published)"), std::string::npos) << r.out;
  if (r.exit_code != 0) return 0;
  const json doc = read_json(out);
  const auto ref_file = tmp.path() / "reference.json";
  const auto py = test::run_command(
      "python3 '" + std::string(RAR_SOURCE_DIR) + "/tests/tree/tree_reference.py' '" +
      (data / "main_data.json").string() + "' '" + (m2s / "default_gpt4o").string() + "' '" +
      out.string() + "' > '" + ref_file.string() + "'");
  EXPECT_EQ(py.exit_code, 0) << py.out;
  if (py.exit_code != 0) return 0;
  const json ref = read_json(ref_file);
  int compared = 0;
  *invalid = 0;
  for (const auto& [label, key] :
       std::vector<std::pair<std::string, std::string>>{{"manual2skill (published)", "published"},
                                                        {"flat (one step)", "flat"},
                                                        {"left-deep chain", "chain"}}) {
    for (const auto& it : row(doc, label).at("items")) {
      const std::string id = it.at("item");
      const json& want = ref.at(key).at(id);
      for (const auto& [metric, value] : it.at("metrics").items()) {
        const json& w = want.at(metric);
        if (w.is_null()) continue;  // the script does not enumerate this many relabellings
        const double got = value.is_boolean() ? double(value.get<bool>()) : value.get<double>();
        EXPECT_NEAR(got, w.get<double>(), 1e-12) << label << " " << id << " " << metric;
        ++compared;
      }
      if (key == "published" && !it.at("metrics").at("valid").get<bool>()) ++*invalid;
    }
  }
  return compared;
}

TEST(TreesCli, ScorerAgreesWithThePlainScriptOnManual2SkillItemByItem) {
  RAR_REQUIRE_REAL_DATA(data);
  const auto m2s = manual2skill_dir();
  if (m2s.empty()) {
    if (test::in_ci()) FAIL() << "Manual2Skill's trees missing in CI (set RAR_MANUAL2SKILL)";
    GTEST_SKIP() << "../shared/manual2skill not found (set RAR_MANUAL2SKILL)";
  }
  if (test::run_command("python3 -c pass").exit_code != 0) {
    if (test::in_ci()) FAIL() << "python3 is needed for tree_reference.py";
    GTEST_SKIP() << "no python3";
  }
  // All 102 items, every part its own class (deriving all classes takes minutes).
  int invalid = 0;
  EXPECT_EQ(check_against_script(data, m2s, "--no-derived-classes", &invalid), 3 * 102 * 9);
  // Manual2Skill's README: 19 of the 102 published trees are not valid trees of their item.
  EXPECT_EQ(invalid, 19);
  // Items with interchangeable parts derived from their meshes, for the class metrics.
  EXPECT_EQ(check_against_script(data, m2s,
                                 "--items Table/lack,Chair/kaustby,Chair/sigurd,Chair/preben,"
                                 "Misc/vittsjo_2,Table/sjalland",
                                 &invalid),
            3 * 6 * 9);
}

TEST(TreesCli, GroundTruthAsAPublishedDirectoryScoresOneEverywhere) {
  RAR_REQUIRE_REAL_DATA(data);
  test::TempDir tmp;
  const json items = read_json(data / "main_data.json");
  for (const auto& it : items) {
    const auto dir =
        tmp.path() / "gt" / it.at("category").get<std::string>() / it.at("name").get<std::string>();
    std::filesystem::create_directories(dir);
    std::ofstream(dir / "tree.json") << json(it.at("assembly_tree").dump()).dump();  // string form
  }
  const auto out = tmp.path() / "trees.json";
  const auto r =
      test::rar_eval("--data '" + data.string() + "' --work '" + (tmp.path() / "work").string() +
                     "' trees --floors flat --no-derived-classes --resamples 20 "
                     "--published 'gt=" +
                     (tmp.path() / "gt").string() + "' --json '" + out.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("### Paired tests: gt (published) against each other row"),
            std::string::npos)
      << r.out;
  const json doc = read_json(out);
  for (const auto& [metric, v] : row(doc, "gt (published)").at("overall").items())
    EXPECT_EQ(v.at("value").get<double>(), 1.0) << metric;
  // The flat floor is exact on the 11 flat items only.
  EXPECT_NEAR(row(doc, "flat (one step)").at("overall").at("exact").at("value").get<double>(),
              11.0 / 102.0, 1e-12);
}

TEST(TreesCli, UsageAndDataErrors) {
  test::TempDir tmp;
  std::ofstream(tmp.path() / "main_data.json")
      << R"([{"category": "Chair", "name": "a", "parts_ct": 2, "assembly_tree": [0, 1], "connection_relation": [[0, 1]]}])";
  const std::string base = "--data '" + tmp.path().string() + "' --work '" +
                           (tmp.path() / "work").string() + "' trees --floors flat ";
  auto r = test::rar_eval(base + "--published nodir");
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_NE(r.out.find("expected NAME=DIR"), std::string::npos) << r.out;
  r = test::rar_eval(base + "--published 'x=" + (tmp.path() / "none").string() + "'");
  EXPECT_EQ(r.exit_code, 3) << r.out;
  EXPECT_NE(r.out.find("not a directory of tree files"), std::string::npos) << r.out;
  r = test::rar_eval("--data '" + tmp.path().string() + "' trees --floors flat,tall");
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_NE(r.out.find("unknown tree floor 'tall'"), std::string::npos) << r.out;
  // A missing mesh: the item's classes are marked incomplete, and the table says so.
  r = test::rar_eval("--data '" + tmp.path().string() + "' --work '" +
                     (tmp.path() / "work").string() + "' dataset equivalence");
  EXPECT_EQ(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find("1 items incomplete"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace rar
