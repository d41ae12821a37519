// `rar-eval dataset stats`: the same figures as Markdown and CSV (rounded) and as JSON
// (numbers as numbers, unrounded; empty cells null).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "rar/dataset.hpp"
#include "rar/report.hpp"

namespace {

using nlohmann::json;

// Three chairs of 3, 3 and 4 parts with 2, 3 and 3 connections: means 10/3 and 8/3.
const char* kThreeItems = R"([
  {"category": "Chair", "name": "a", "parts_ct": 3, "connection_relation": [[0, 1], [1, 2]]},
  {"category": "Chair", "name": "b", "parts_ct": 3,
   "connection_relation": [[0, 1], [1, 2], [0, 2]]},
  {"category": "Chair", "name": "c", "parts_ct": 4,
   "connection_relation": [[0, 1], [1, 2], [2, 3]]}
])";

const json& table(const json& doc, const std::string& id) {
  for (const auto& t : doc["tables"])
    if (t["id"] == id) return t;
  throw std::runtime_error("no table " + id);
}

TEST(DatasetStats, JsonHasNumbersUnroundedAndMarkdownRoundsThem) {
  rar::Dataset ds = rar::Dataset::parse(kThreeItems, "main_data.json");
  json doc = rar::dataset_stats_json(ds);
  EXPECT_EQ(doc["format_version"], rar::kReportFormatVersion);
  EXPECT_EQ(doc["items"].size(), 3u);

  const json& totals = table(doc, "dataset_totals")["rows"];
  ASSERT_EQ(totals.size(), 3u);
  EXPECT_EQ(totals[0]["Quantity"], "Items");
  EXPECT_TRUE(totals[0]["Total"].is_number_integer());
  EXPECT_EQ(totals[0]["Total"], 3);
  EXPECT_TRUE(totals[0]["Mean"].is_null());
  const json& parts = totals[1];
  EXPECT_EQ(parts["Quantity"], "Parts");
  EXPECT_TRUE(parts["Total"].is_number_integer());
  EXPECT_EQ(parts["Total"], 10);
  EXPECT_TRUE(parts["Mean"].is_number_float());
  EXPECT_DOUBLE_EQ(parts["Mean"].get<double>(), 10.0 / 3);
  EXPECT_NEAR(parts["Std"].get<double>(), 0.577350269, 1e-9);
  EXPECT_EQ(parts["Min"], 3);
  EXPECT_EQ(parts["Max"], 4);
  EXPECT_DOUBLE_EQ(totals[2]["Mean"].get<double>(), 8.0 / 3);

  const json& cats = table(doc, "dataset_by_category")["rows"];
  ASSERT_EQ(cats.size(), 1u);
  EXPECT_EQ(cats[0]["Category"], "Chair");
  EXPECT_EQ(cats[0]["Count"], 3);
  EXPECT_DOUBLE_EQ(cats[0]["Avg Parts"].get<double>(), 10.0 / 3);
  const json& buckets = table(doc, "dataset_by_parts")["rows"];
  EXPECT_EQ(buckets[0]["Parts"], "1-5");
  EXPECT_EQ(buckets[0]["Count"], 3);
  for (const auto& row : table(doc, "dataset_assets")["rows"])
    EXPECT_TRUE(row["Value"].is_number_integer()) << row;

  // The same figures, rounded, as text.
  std::string md = rar::render_tables(rar::dataset_tables(ds), rar::TableFormat::kMarkdown);
  EXPECT_NE(md.find("| Items | 3 |  |  |  |  |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Parts | 10 | 3.33 | 0.58 | 3 | 4 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Connections | 8 | 2.67 | 0.58 | 2 | 3 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Chair | 3 | 3.3 | 2.7 |"), std::string::npos) << md;
  std::string csv = rar::render_tables(rar::dataset_tables(ds), rar::TableFormat::kCsv);
  EXPECT_NE(csv.find("dataset_totals,Parts,10,3.33,0.58,3,4\n"), std::string::npos) << csv;
}

}  // namespace
