// Dataset loader: the official schema, normalization of the ground truth, asset status,
// and every kind of bad input named in the foundation issue.
#include "rar/dataset.hpp"

#include <gtest/gtest.h>

#include <fstream>

#include "rar/mesh.hpp"
#include "support.hpp"

using rar::DataError;
using rar::Dataset;
using rar::Edge;

namespace {

const char* kTwoItems = R"([
  {"category": "Bench", "name": "applaro", "parts_ct": 4, "assembly_tree": [[0, 1, 2], 3],
   "connection_relation": [[0, 2], [3, 0], [1, 2], [1, 3]]},
  {"category": "Chair", "name": "agam", "parts_ct": 3, "assembly_tree": [0, [1, 2]],
   "connection_relation": [[0, 1], [1, 2]],
   "steps": [{"page_id": 2, "parts": ["0", "1,2"], "connections": [["0", "1,2"]]}],
   "geometric_equivalence_relation": {"0": ["1", "2"]}}
])";

// Expects parse() to throw a DataError whose message contains every given fragment.
void expect_error(const std::string& json, std::initializer_list<const char*> fragments) {
  try {
    Dataset::parse(json, "main_data.json");
    FAIL() << "no error for: " << json;
  } catch (const DataError& e) {
    for (const char* f : fragments) EXPECT_NE(std::string(e.what()).find(f), std::string::npos)
        << "message '" << e.what() << "' lacks '" << f << "'";
  }
}

std::string item(const std::string& fields) {
  return R"([{"category": "Chair", "name": "x", "parts_ct": 3, )" + fields + "}]";
}

}  // namespace

TEST(Dataset, ParsesEveryField) {
  Dataset ds = Dataset::parse(kTwoItems, "t.json");
  ASSERT_EQ(ds.items().size(), 2u);
  const auto& b = ds.items()[0];
  EXPECT_EQ(b.id(), "Bench/applaro");
  EXPECT_EQ(b.parts_ct, 4);
  // [3, 0] is normalized to (0, 3); the set is sorted.
  EXPECT_EQ(b.connections, (rar::EdgeSet{{0, 2}, {0, 3}, {1, 2}, {1, 3}}));
  ASSERT_EQ(b.assembly_tree.children.size(), 2u);
  EXPECT_EQ(b.assembly_tree.children[0].children.size(), 3u);
  EXPECT_EQ(b.assembly_tree.children[1].part, 3);
  EXPECT_TRUE(b.steps.empty());

  const auto& a = ds.items()[1];
  ASSERT_EQ(a.steps.size(), 1u);
  EXPECT_EQ(a.steps[0].page_id, 2);
  EXPECT_EQ(a.steps[0].parts, (std::vector<std::vector<int>>{{0}, {1, 2}}));
  ASSERT_EQ(a.steps[0].connections.size(), 1u);
  EXPECT_EQ(a.steps[0].connections[0].second, (std::vector<int>{1, 2}));
  EXPECT_EQ(a.geometric_equivalence.at("0"), (std::vector<std::string>{"1", "2"}));
  EXPECT_EQ(a.candidate_pairs(), 3);
}

TEST(Dataset, FindAndSelect) {
  Dataset ds = Dataset::parse(kTwoItems, "t.json");
  EXPECT_NE(ds.find("Chair/agam"), nullptr);
  EXPECT_EQ(ds.find("Chair/nope"), nullptr);
  EXPECT_EQ(ds.select("all").size(), 2u);
  EXPECT_EQ(ds.select("Chair").size(), 1u);
  auto two = ds.select("Chair/agam,Bench/applaro");
  ASSERT_EQ(two.size(), 2u);
  EXPECT_EQ(two[0]->id(), "Bench/applaro");  // dataset order
  EXPECT_THROW(ds.select("Chair/nope"), DataError);
}

TEST(Dataset, MalformedJsonNamesLineAndColumn) {
  expect_error("[\n  {\"category\": \"Chair\",\n   \"name\": }\n]", {"main_data.json:3:", "malformed JSON"});
  expect_error("", {"main_data.json:", "malformed JSON"});
}

TEST(Dataset, SchemaErrorsNameItemAndField) {
  expect_error("{}", {"list of items"});
  expect_error("[1]", {"item #0", "object"});
  expect_error(R"([{"name": "x", "parts_ct": 2, "connection_relation": []}])", {"'category'", "missing"});
  expect_error(R"([{"category": 5, "name": "x", "parts_ct": 2, "connection_relation": []}])",
               {"'category'", "expected a string", "number"});
  expect_error(R"([{"category": "Chair", "name": "x", "parts_ct": "3", "connection_relation": []}])",
               {"Chair/x", "'parts_ct'", "expected an integer"});
  expect_error(item(R"("connection_relation": 3)"), {"Chair/x", "'connection_relation'", "list"});
  expect_error(item(R"("connection_relation": [[0]])"), {"connection_relation'[0]", "pair"});
  expect_error(item(R"("connection_relation": [[0, 1.5]])"), {"expected an integer"});
  expect_error(item(R"("steps": 1, "connection_relation": [])"), {"'steps'", "list"});
  expect_error(item(R"("steps": [{"page_id": 0}], "connection_relation": [])"), {"1-based"});
  expect_error(item(R"("steps": [{"parts": ["0,x"]}], "connection_relation": [])"), {"comma-joined"});
  expect_error(item(R"("steps": [{"parts": ["0,7"]}], "connection_relation": [])"), {"part id 7"});
  expect_error(item(R"("assembly_tree": [0, [9]], "connection_relation": [])"), {"'assembly_tree'", "part id 9"});
  expect_error(item(R"("geometric_equivalence_relation": [], "connection_relation": [])"),
               {"geometric_equivalence_relation", "object"});
}

TEST(Dataset, GroundTruthErrorsNameThePair) {
  expect_error(item(R"("connection_relation": [[0, 3]])"), {"Chair/x", "[0, 3]", "outside [0, 3)"});
  expect_error(item(R"("connection_relation": [[-1, 2]])"), {"[-1, 2]", "outside"});
  expect_error(item(R"("connection_relation": [[1, 1]])"), {"[1, 1]", "self-loop"});
  expect_error(item(R"("connection_relation": [[0, 1], [1, 0]])"), {"[1, 0]", "duplicate"});
}

TEST(Dataset, NamesThatEscapeTheDataDirAreRejected) {
  for (const char* bad : {"..", "../etc", "a/b", "a\\\\b", "", "."}) {
    std::string json = std::string(R"([{"category": "Chair", "name": ")") + bad +
                       R"(", "parts_ct": 2, "connection_relation": []}])";
    expect_error(json, {"'name'"});
  }
  expect_error(R"([{"category": "../x", "name": "y", "parts_ct": 2, "connection_relation": []}])",
               {"'category'", "plain name"});
}

TEST(Dataset, DuplicateItemsAreAnError) {
  std::string one = R"({"category": "Chair", "name": "x", "parts_ct": 2, "connection_relation": []})";
  expect_error("[" + one + "," + one + "]", {"Chair/x", "duplicate item"});
}

TEST(Dataset, AssetStatusFlagsMissingMeshesAndManuals) {
  rar::test::TempDir tmp;
  auto root = tmp.path();
  std::filesystem::create_directories(root / "parts/Chair/x");
  std::filesystem::create_directories(root / "pdfs/Chair/x");
  std::ofstream(root / "parts/Chair/x/00.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  std::ofstream(root / "parts/Chair/x/02.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  std::ofstream(root / "pdfs/Chair/x/0.pdf") << "%PDF-1.4\n%%EOF\n";
  std::ofstream(root / "pdfs/Chair/x/1.pdf") << "%PDF-1.4\n%%EOF\n";
  std::ofstream(root / "main_data.json") << item(R"("connection_relation": [[0, 1]])");
  Dataset ds = Dataset::load(root);
  const auto& st = ds.items()[0].assets;
  EXPECT_EQ(st.missing_parts, (std::vector<int>{1}));
  EXPECT_TRUE(st.meshes[1].empty());
  EXPECT_EQ(st.meshes[2].filename(), "02.obj");
  ASSERT_EQ(st.manuals.size(), 2u);
  EXPECT_EQ(st.manuals[1].filename(), "1.pdf");
  EXPECT_FALSE(st.complete());
}

TEST(Dataset, MissingFileIsAClearError) {
  rar::test::TempDir tmp;
  try {
    Dataset::load(tmp.path());
    FAIL();
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("main_data.json: not found"), std::string::npos);
  }
}

TEST(Dataset, PartBuckets) {
  EXPECT_EQ(rar::part_bucket(2), "1-5");
  EXPECT_EQ(rar::part_bucket(5), "1-5");
  EXPECT_EQ(rar::part_bucket(6), "6-10");
  EXPECT_EQ(rar::part_bucket(15), "11-15");
  EXPECT_EQ(rar::part_bucket(16), "16+");
}

TEST(Mesh, LoadsTrianglesAndMeasures) {
  rar::test::TempDir tmp;
  auto p = tmp.path() / "cube.obj";
  // A unit cube as 12 triangles (outward faces).
  std::ofstream(p) << "mtllib missing.mtl\n"
                      "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
                      "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n"
                      "f 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";
  rar::TriangleMesh m = rar::load_mesh(p);
  EXPECT_EQ(m.vertices.size(), 8u);
  EXPECT_EQ(m.triangles.size(), 12u);
  EXPECT_NEAR(m.volume(), 1.0, 1e-12);
  EXPECT_NEAR(m.surface_area(), 6.0, 1e-12);
  EXPECT_EQ(m.bounds.size(), (rar::Vec3{1, 1, 1}));
}

TEST(Mesh, BadMeshesThrowNamingTheFile) {
  rar::test::TempDir tmp;
  EXPECT_THROW(rar::load_mesh(tmp.path() / "absent.obj"), std::runtime_error);
  auto empty = tmp.path() / "empty.obj";
  std::ofstream(empty) << "# nothing\n";
  try {
    rar::load_mesh(empty);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("empty.obj"), std::string::npos);
  }
  auto garbage = tmp.path() / "garbage.obj";
  std::ofstream(garbage) << "\x01\x02 this is not an obj\nf 9 9 9\n";
  EXPECT_THROW(rar::load_mesh(garbage), std::runtime_error);
}

TEST(RealData, LoadsAll102Items) {
  RAR_REQUIRE_REAL_DATA(dir);
  Dataset ds = Dataset::load(dir);
  ASSERT_EQ(ds.items().size(), 102u);
  long parts = 0, conns = 0;
  int flagged = 0;
  for (const auto& it : ds.items()) {
    parts += it.parts_ct;
    conns += static_cast<long>(it.connections.size());
    if (!it.assets.missing_parts.empty()) ++flagged;
    EXPECT_FALSE(it.assets.manuals.empty()) << it.id();
  }
  EXPECT_EQ(parts, 754);
  EXPECT_EQ(conns, 1131);
  EXPECT_EQ(flagged, 14);
  EXPECT_EQ(ds.find("Chair/herman")->assets.missing_parts, (std::vector<int>{1, 2, 3, 4}));
  EXPECT_EQ(ds.find("Chair/fanbyn")->assets.manuals.size(), 2u);
}
