// rar-eval prepare end to end, on a two-item dataset: one real item (Chair/skogsta, the
// smallest), and its copy with a truncated manual and a missing mesh; and render_overviews,
// the overview batch it runs.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "assets_support.hpp"
#include "rar/assets.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::rar_eval;
using test::real_item;
using test::shell_quote;
using test::TempDir;

// <dir>/main_data.json with Chair/skogsta as in the real data and Chair/skogsta_bad,
// its copy with a truncated 0.pdf and the last part's mesh missing.
void make_small_dataset(const fs::path& real, const fs::path& dir) {
  const auto all = nlohmann::json::parse(read_file(real / "main_data.json"));
  nlohmann::json items = nlohmann::json::array();
  for (const auto& it : all)
    if (it.at("category") == "Chair" && it.at("name") == "skogsta") items.push_back(it);
  ASSERT_EQ(items.size(), 1u);
  nlohmann::json bad = items[0];
  bad["name"] = "skogsta_bad";
  items.push_back(bad);
  write_file_atomic(dir / "main_data.json", items.dump());

  const int parts = items[0].at("parts_ct").get<int>();
  for (const std::string name : {"skogsta", "skogsta_bad"}) {
    fs::create_directories(dir / "parts" / "Chair" / name);
    fs::create_directories(dir / "pdfs" / "Chair" / name);
    for (int i = 0; i < parts; ++i) {
      if (name == "skogsta_bad" && i == parts - 1) continue;
      char file[16];
      std::snprintf(file, sizeof file, "%02d.obj", i);
      fs::create_symlink(real / "parts" / "Chair" / "skogsta" / file,
                         dir / "parts" / "Chair" / name / file);
    }
  }
  const fs::path pdf = real / "pdfs" / "Chair" / "skogsta" / "0.pdf";
  fs::create_symlink(pdf, dir / "pdfs" / "Chair" / "skogsta" / "0.pdf");
  const std::string bytes = read_file(pdf);
  write_file_atomic(dir / "pdfs" / "Chair" / "skogsta_bad" / "0.pdf",
                    bytes.substr(0, bytes.size() * 2 / 3));
}

TEST(PrepareCommand, RendersEverythingReportsTheBrokenItemAndCachesTheRest) {
  RAR_REQUIRE_REAL_DATA(real);
  TempDir data, work;
  make_small_dataset(real, data.path());
  const int pages = pdf_page_count(real / "pdfs" / "Chair" / "skogsta" / "0.pdf");
  const std::string p = std::to_string(pages);
  const int last_part = real_item(real, "Chair/skogsta").parts_ct - 1;
  const std::string args =
      "--data " + shell_quote(data.path()) + " --work " + shell_quote(work.path()) + " prepare";

  const auto first = rar_eval(args + " --jobs 2");
  EXPECT_EQ(first.exit_code, 3) << first.out;  // a data error, after writing the rest
  EXPECT_NE(first.out.find("Chair/skogsta_bad: manual"), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("truncated"), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("Chair/skogsta_bad: part_" + std::to_string(last_part)),
            std::string::npos)
      << first.out;
  EXPECT_NE(first.out.find(p + " pages (" + p + " rendered, 0 cached)"), std::string::npos)
      << first.out;
  EXPECT_NE(first.out.find("2 items (2 rendered, 0 cached), 1 placeholder tiles"),
            std::string::npos)
      << first.out;
  int pngs = 0;
  for (const auto& e : fs::recursive_directory_iterator(work.path()))
    pngs += e.path().extension() == ".png";
  EXPECT_EQ(pngs, pages + 2);  // skogsta's pages, two overviews

  const auto second = rar_eval(args);
  EXPECT_EQ(second.exit_code, 3) << second.out;
  EXPECT_NE(second.out.find(p + " pages (0 rendered, " + p + " cached)"), std::string::npos)
      << second.out;
  EXPECT_NE(second.out.find("2 items (0 rendered, 2 cached)"), std::string::npos) << second.out;

  const auto good = rar_eval(args + " --items Chair/skogsta --no-overviews --format jpeg");
  EXPECT_EQ(good.exit_code, 0) << good.out;
  EXPECT_NE(good.out.find(p + " pages (" + p + " rendered, 0 cached) at 100 dpi jpeg"),
            std::string::npos)
      << good.out;

  EXPECT_EQ(rar_eval(args + " --format gif").exit_code, 2);
  EXPECT_EQ(rar_eval(args + " --items Chair/nonexistent").exit_code, 3);
}

// render_overviews, the batch `prepare` runs: one result per item in order, each item
// reported once to on_item, the cache on a second call, and a failure kept to its item.
// Items without meshes (placeholder tiles) need no dataset.
TEST(RenderOverviews, OneResultPerItemInOrderEachReportedOnce) {
  TempDir work;
  std::vector<Item> made(3);
  for (std::size_t k = 0; k < made.size(); ++k) {
    made[k].category = "Toy";
    made[k].name = "t" + std::to_string(k);
    made[k].parts_ct = static_cast<int>(k) + 2;
  }
  const std::vector<const Item*> items{&made[0], &made[1], &made[2]};
  OverviewBatchOptions o;
  o.overview.tile_px = 64;
  o.workers = 2;
  std::vector<int> seen;
  o.on_item = [&](int done, int total, int failed) {
    EXPECT_EQ(total, 3);
    EXPECT_EQ(failed, 0);
    seen.push_back(done);
  };
  const auto first = render_overviews(items, work.path(), o);
  EXPECT_EQ(seen, (std::vector<int>{1, 2, 3}));
  ASSERT_EQ(first.size(), 3u);
  for (std::size_t k = 0; k < first.size(); ++k) {
    EXPECT_TRUE(first[k].ok()) << first[k].error;
    EXPECT_EQ(first[k].overview.item, made[k].id());
    EXPECT_FALSE(first[k].overview.cached);
    EXPECT_EQ(first[k].overview.placeholder_parts.size(),
              static_cast<std::size_t>(made[k].parts_ct));
    EXPECT_TRUE(fs::exists(first[k].overview.image));
  }
  o.on_item = {};
  for (const auto& r : render_overviews(items, work.path(), o)) EXPECT_TRUE(r.overview.cached);

  // A work dir that cannot be written: every item fails, named, and none throws.
  write_file_atomic(work.path() / "file", "x");
  int last_failed = -1;
  o.on_item = [&](int, int, int failed) { last_failed = failed; };
  const auto bad = render_overviews(items, work.path() / "file", o);
  EXPECT_EQ(last_failed, 3);
  for (std::size_t k = 0; k < bad.size(); ++k) {
    EXPECT_FALSE(bad[k].ok());
    EXPECT_EQ(bad[k].error.rfind(made[k].id() + ": overview: ", 0), 0u) << bad[k].error;
  }
}

}  // namespace
}  // namespace rar
