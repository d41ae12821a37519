// Manual pages on real IKEA manuals, checked against poppler-utils (pdfinfo, pdftoppm).
#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <regex>
#include <sstream>

#include "assets/mat_image.hpp"
#include "assets_support.hpp"
#include "rar/assets.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::command_stdout;
using test::real_item;
using test::shell_quote;
using test::TempDir;

int pdfinfo_pages(const fs::path& pdf) {
  const std::string out = command_stdout("pdfinfo " + shell_quote(pdf));
  std::smatch m;
  static const std::regex pages_re(R"(Pages:\s+(\d+))");
  if (!std::regex_search(out, m, pages_re)) {
    ADD_FAILURE() << "pdfinfo printed no page count for " << pdf;
    return -1;
  }
  return std::stoi(m[1]);
}

// A one-page PDF whose Standard security handler entries match no password, so it cannot
// be opened without one (what an encrypted manual looks like to us).
std::string locked_pdf() {
  std::vector<std::string> objects = {
      "<< /Type /Catalog /Pages 2 0 R >>", "<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
      "<< /Type /Page /Parent 2 0 R /MediaBox [0 0 200 200] >>",
      "<< /Filter /Standard /V 1 /R 2 /Length 40 /P -4 /O <" + std::string(64, 'a') + "> /U <" +
          std::string(64, 'b') + "> >>"};
  std::string pdf = "%PDF-1.4\n";
  std::vector<std::size_t> offsets;
  for (std::size_t i = 0; i < objects.size(); ++i) {
    offsets.push_back(pdf.size());
    pdf += std::to_string(i + 1) + " 0 obj\n" + objects[i] + "\nendobj\n";
  }
  const std::size_t xref = pdf.size();
  pdf += "xref\n0 " + std::to_string(objects.size() + 1) + "\n0000000000 65535 f \n";
  for (std::size_t off : offsets) {
    char line[32];
    std::snprintf(line, sizeof line, "%010zu 00000 n \n", off);
    pdf += line;
  }
  pdf += "trailer\n<< /Size " + std::to_string(objects.size() + 1) +
         " /Root 1 0 R /Encrypt 4 0 R /ID [<" + std::string(32, 'c') + "> <" +
         std::string(32, 'c') + ">] >>\nstartxref\n" + std::to_string(xref) + "\n%%EOF\n";
  return pdf;
}

TEST(ManualPages, PageCountsAndOrderMatchPdfinfo) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  // fanbyn has two manuals (0.pdf, 1.pdf): page order must run across both.
  const Item& fanbyn = real_item(root, "Chair/fanbyn");
  const Item& klappsta = real_item(root, "Chair/klappsta");
  ASSERT_EQ(fanbyn.assets.manuals.size(), 2u);
  const auto results = render_manual_pages({&fanbyn, &klappsta}, work.path());
  ASSERT_EQ(results.size(), 2u);

  for (const auto& [item, r] :
       {std::pair{&fanbyn, &results[0]}, std::pair{&klappsta, &results[1]}}) {
    SCOPED_TRACE(item->id());
    EXPECT_EQ(r->item, item->id());
    EXPECT_TRUE(r->errors.empty()) << r->errors.front();
    int expected = 0;
    for (std::size_t k = 0; k < item->assets.manuals.size(); ++k) {
      const int pages = pdfinfo_pages(item->assets.manuals[k]);
      EXPECT_EQ(pdf_page_count(item->assets.manuals[k]), pages);
      for (int p = 0; p < pages; ++p) {
        ASSERT_LT(expected, static_cast<int>(r->pages.size()));
        const ManualPage& page = r->pages[expected];
        EXPECT_EQ(page.index, expected);
        EXPECT_EQ(page.manual, static_cast<int>(k));
        EXPECT_EQ(page.page_in_pdf, p);
        EXPECT_EQ(page.pdf, item->assets.manuals[k]);
        EXPECT_TRUE(fs::exists(page.image));
        EXPECT_EQ(read_file(page.text_file), page.text);
        ++expected;
      }
    }
    EXPECT_EQ(static_cast<int>(r->pages.size()), expected);
    EXPECT_EQ(r->rendered, expected);
    ASSERT_NE(r->cover(), nullptr);
    EXPECT_EQ(r->cover(), &r->pages.front());
    EXPECT_EQ(r->cover()->pdf.filename(), "0.pdf");
  }
}

TEST(ManualPages, RenderedPageMatchesPdftoppm) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  const Item& item = real_item(root, "Chair/klappsta");
  const ManualPages r = render_manual_pages(item, work.path());
  ASSERT_TRUE(r.ok());
  for (int page : {0, 2}) {  // the cover and an instruction page
    SCOPED_TRACE("page " + std::to_string(page + 1));
    const std::string n = std::to_string(page + 1);
    const fs::path prefix = work.path() / ("ref-" + n);
    command_stdout("pdftoppm -r 100 -png -singlefile -f " + n + " -l " + n + " " +
                   shell_quote(item.assets.manuals[0]) + " " + shell_quote(prefix));
    const cv::Mat ref = rar::bgr_mat_of(rar::read_image(prefix.string() + ".png"));
    const cv::Mat ours = rar::bgr_mat_of(rar::read_image(r.pages[page].image));
    ASSERT_FALSE(ref.empty());
    ASSERT_FALSE(ours.empty());
    ASSERT_EQ(ours.size(), ref.size());
    EXPECT_EQ(ours.cols, r.pages[page].width);
    // Measure: mean absolute difference over all pixels and channels (0..255), and PSNR.
    // Both come from poppler's Splash rasterizer, so only rounding should differ.
    cv::Mat diff;
    cv::absdiff(ours, ref, diff);
    const cv::Scalar per_channel = cv::mean(diff);
    const double mad = (per_channel[0] + per_channel[1] + per_channel[2]) / 3;
    const double psnr = cv::PSNR(ours, ref);
    RecordProperty("mean_abs_diff_page" + n, std::to_string(mad));
    RecordProperty("psnr_page" + n, std::to_string(psnr));
    EXPECT_LT(mad, 1.0);
    EXPECT_GT(psnr, 35.0);
    // And the page is not blank: a manual page has ink.
    cv::Mat gray;
    cv::cvtColor(ours, gray, cv::COLOR_BGR2GRAY);
    EXPECT_GT(cv::countNonZero(gray < 128), 500);
  }
}

TEST(ManualPages, SecondRunIsServedFromTheCache) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  const Item& item = real_item(root, "Chair/klappsta");
  const ManualPages first = render_manual_pages(item, work.path());
  ASSERT_TRUE(first.ok());
  EXPECT_GT(first.rendered, 0);
  EXPECT_EQ(first.cached, 0);
  const auto mtime = fs::last_write_time(first.pages[0].image);

  const ManualPages second = render_manual_pages(item, work.path());
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(second.rendered, 0);
  EXPECT_EQ(second.cached, first.rendered);
  ASSERT_EQ(second.pages.size(), first.pages.size());
  for (std::size_t i = 0; i < first.pages.size(); ++i) {
    EXPECT_EQ(second.pages[i].image, first.pages[i].image);
    EXPECT_EQ(second.pages[i].text, first.pages[i].text);
    EXPECT_EQ(second.pages[i].width, first.pages[i].width);
  }
  EXPECT_EQ(fs::last_write_time(first.pages[0].image), mtime);

  // Other parameters are other files: JPEG at 50 DPI renders again, beside the PNGs.
  PageRenderOptions jpeg;
  jpeg.format = ImageFormat::jpeg;
  jpeg.dpi = 50;
  const ManualPages third = render_manual_pages(item, work.path(), jpeg);
  ASSERT_TRUE(third.ok());
  EXPECT_EQ(third.rendered, first.rendered);
  EXPECT_EQ(third.pages[0].image.extension(), ".jpg");
  EXPECT_NEAR(third.pages[0].width * 2, first.pages[0].width, 2);
}

TEST(ManualPages, IdenticalPdfsOfTwoItemsRenderOnce) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  // The corpus ships the same 1.pdf for Chair/sjalland and Table/sjalland.
  const Item& chair = real_item(root, "Chair/sjalland");
  const Item& table = real_item(root, "Table/sjalland");
  ASSERT_EQ(chair.assets.manuals.size(), 2u);
  ASSERT_EQ(sha256_file(chair.assets.manuals[1]), sha256_file(table.assets.manuals[1]));
  const auto r = render_manual_pages({&chair, &table}, work.path());
  ASSERT_TRUE(r[0].ok());
  ASSERT_TRUE(r[1].ok());
  const int shared = pdfinfo_pages(chair.assets.manuals[1]);
  EXPECT_EQ(r[1].cached, shared);
  EXPECT_EQ(r[1].rendered, pdfinfo_pages(table.assets.manuals[0]));
  const ManualPage& a = r[0].pages[r[0].pages.size() - 1];
  const ManualPage& b = r[1].pages[r[1].pages.size() - 1];
  EXPECT_EQ(a.image, b.image);
  EXPECT_EQ(b.pdf, table.assets.manuals[1]);
  EXPECT_EQ(b.manual, 1);
  EXPECT_EQ(b.page_in_pdf, shared - 1);
}

TEST(ManualPages, BadPdfsAreReportedPerItemAndTheRestRenders) {
  RAR_REQUIRE_REAL_DATA(root);
  TempDir work;
  TempDir inputs;
  const Item& good = real_item(root, "Chair/klappsta");
  const std::string real = read_file(good.assets.manuals[0]);

  auto make_item = [&](const std::string& name, const std::string& bytes) {
    Item item;
    item.category = "Test";
    item.name = name;
    const fs::path pdf = inputs.path() / name / "0.pdf";
    write_file_atomic(pdf, bytes);
    item.assets.manuals.push_back(pdf);
    return item;
  };
  const Item truncated = make_item("truncated", real.substr(0, real.size() / 2));
  const Item garbage = make_item("garbage", std::string(5000, 'x') + "%%EOF\n");
  const Item locked = make_item("locked", locked_pdf());
  Item missing;
  missing.category = "Test";
  missing.name = "missing";
  missing.assets.manuals.push_back(inputs.path() / "missing" / "0.pdf");
  // A good first manual and a broken second one: the good pages are kept.
  Item half = good;
  half.name = "half";
  const fs::path half_second = inputs.path() / "half" / "1.pdf";
  write_file_atomic(half_second, real.substr(0, real.size() / 3));
  half.assets.manuals.push_back(half_second);

  const auto results =
      render_manual_pages({&truncated, &garbage, &good, &locked, &missing, &half}, work.path());
  ASSERT_EQ(results.size(), 6u);
  struct Bad {
    std::size_t index;
    const Item* item;
    std::string why;
  };
  for (const auto& [i, item, why] :
       {Bad{0, &truncated, "truncated"}, Bad{1, &garbage, "poppler cannot open"},
        Bad{3, &locked, "encrypted"}, Bad{4, &missing, "not found"}}) {
    SCOPED_TRACE(item->id());
    const ManualPages& r = results[i];
    EXPECT_FALSE(r.ok());
    EXPECT_TRUE(r.pages.empty());
    ASSERT_EQ(r.errors.size(), 1u);
    EXPECT_NE(r.errors[0].find(item->id()), std::string::npos) << r.errors[0];
    EXPECT_NE(r.errors[0].find(item->assets.manuals[0].string()), std::string::npos) << r.errors[0];
    EXPECT_NE(r.errors[0].find(why), std::string::npos) << r.errors[0];
    EXPECT_EQ(r.cover(), nullptr);
  }
  EXPECT_TRUE(results[2].ok());
  EXPECT_EQ(static_cast<int>(results[2].pages.size()), pdfinfo_pages(good.assets.manuals[0]));
  EXPECT_EQ(results[5].pages.size(), results[2].pages.size());
  ASSERT_EQ(results[5].errors.size(), 1u);
  EXPECT_NE(results[5].errors[0].find("1.pdf"), std::string::npos);
  EXPECT_THROW(pdf_page_count(truncated.assets.manuals[0]), std::runtime_error);
}

TEST(ManualPages, RejectsUnusableOptions) {
  Item item;
  PageRenderOptions o;
  o.dpi = 0;
  EXPECT_THROW(render_manual_pages(item, "unused", o), std::invalid_argument);
  EXPECT_THROW(parse_image_format("gif"), std::invalid_argument);
  EXPECT_EQ(parse_image_format("jpg"), ImageFormat::jpeg);
  EXPECT_STREQ(image_format_name(ImageFormat::png), "png");
}

}  // namespace
}  // namespace rar
