// librar_pdf.so: manuals opened, rasterized and read with poppler-cpp; page images encoded
// by the image stage (libpng, libjpeg-turbo; see pdf_plugin.hpp for the table).
#include <poppler/cpp/poppler-document.h>
#include <poppler/cpp/poppler-global.h>
#include <poppler/cpp/poppler-image.h>
#include <poppler/cpp/poppler-page-renderer.h>
#include <poppler/cpp/poppler-page.h>

#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "assets/mat_image.hpp"
#include "assets/pdf_plugin.hpp"
#include "rar/log.hpp"

namespace rar {
namespace {

// poppler reports through one global callback. Messages go to the thread-local sink of the
// thread that triggered them (so the opener can attach them to its error), and to debug
// logging; never to stderr, where a damaged PDF would flood the terminal.
thread_local std::string* t_poppler_messages = nullptr;

void on_poppler_message(const std::string& msg, void*) {
  if (t_poppler_messages && t_poppler_messages->size() < 2000) {
    *t_poppler_messages += msg;
    *t_poppler_messages += "; ";
  }
  rar::log::debug("poppler: {}", msg);
}

void install_poppler_sink() {
  static std::once_flag once;
  std::call_once(once, [] { poppler::set_debug_error_function(on_poppler_message, nullptr); });
}

std::string to_utf8(const poppler::ustring& s) {
  const poppler::byte_array bytes = s.to_utf8();
  return std::string(bytes.begin(), bytes.end());
}

std::string encode(const cv::Mat& bgr, ImageFormat format, int jpeg_quality) {
  const Image rgb = image_of_mat(bgr);
  // PNG at level 1, tuned for speed as OpenCV's imencode default was (image.hpp).
  return format == ImageFormat::png ? encode_png(rgb, 1) : encode_jpeg(rgb, jpeg_quality);
}

class PopplerDocument : public PdfDocument {
 public:
  explicit PopplerDocument(std::unique_ptr<poppler::document> doc) : doc_(std::move(doc)) {}

  int pages() const override { return doc_->pages(); }

  Page render_page(int page_no, int dpi, ImageFormat format, int jpeg_quality) const override {
    std::unique_ptr<poppler::page> page(doc_->create_page(page_no));
    if (!page) throw std::runtime_error("page " + std::to_string(page_no + 1) + " is unreadable");
    poppler::page_renderer renderer;
    // What pdftoppm does by default: anti-aliased vectors and text, no hinting.
    renderer.set_render_hints(poppler::page_renderer::antialiasing |
                              poppler::page_renderer::text_antialiasing);
    renderer.set_image_format(poppler::image::format_bgr24);
    const poppler::image img = renderer.render_page(page.get(), dpi, dpi);
    if (!img.is_valid() || img.width() <= 0 || img.height() <= 0)
      throw std::runtime_error("page " + std::to_string(page_no + 1) + " does not render");
    const cv::Mat bgr(img.height(), img.width(), CV_8UC3, const_cast<char*>(img.const_data()),
                      static_cast<std::size_t>(img.bytes_per_row()));
    Page out;
    out.width = img.width();
    out.height = img.height();
    out.image = encode(bgr, format, jpeg_quality);
    out.text = to_utf8(page->text(poppler::rectf(), poppler::page::physical_layout));
    return out;
  }

 private:
  std::unique_ptr<poppler::document> doc_;
};

std::unique_ptr<PdfDocument> open_document(const std::filesystem::path& pdf, std::string* error) {
  install_poppler_sink();
  std::string messages;
  t_poppler_messages = &messages;
  std::unique_ptr<poppler::document> doc(poppler::document::load_from_file(pdf.string()));
  t_poppler_messages = nullptr;
  if (!doc) {
    *error = "poppler cannot open it" + (messages.empty() ? "" : ": " + messages);
    return nullptr;
  }
  if (doc->is_locked()) {
    *error = "encrypted (a password is required)";
    return nullptr;
  }
  if (doc->pages() <= 0) {
    *error = "has no pages";
    return nullptr;
  }
  return std::make_unique<PopplerDocument>(std::move(doc));
}

const PdfPlugin kTable{{PdfPlugin::kAbi, sizeof(PdfPlugin)}, open_document};

}  // namespace
}  // namespace rar

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_pdf_plugin() {
  return &rar::kTable.header;
}
