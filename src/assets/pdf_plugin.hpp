// The table of librar_pdf.so, the plugin that reads manuals with poppler-cpp (and holds
// poppler with its NSS, lcms and openjpeg, so that only the commands that open a PDF map
// them). Private to the assets stage: pages.cpp keeps the cache, the job list and the
// workers, and asks the plugin only to open a document and to render or read one page.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "rar/assets.hpp"
#include "rar/plugin.hpp"

namespace rar {

// One open manual. Not shared between threads (poppler documents are not thread-safe);
// each page worker opens its own.
class PdfDocument {
 public:
  virtual ~PdfDocument() = default;
  virtual int pages() const = 0;  // at least 1

  struct Page {
    std::string image;  // the encoded file (PNG or JPEG, as asked)
    int width = 0, height = 0;
    std::string text;  // UTF-8, poppler's physical layout
  };
  // Page `page` (0-based) rasterized at `dpi` and encoded in `format` (`jpeg_quality` for
  // JPEG). Throws std::runtime_error naming the page ("page 3 does not render").
  virtual Page render_page(int page, int dpi, ImageFormat format, int jpeg_quality) const = 0;
};

struct PdfPlugin {
  static constexpr int kAbi = 1;
  plugin::PluginHeader header;
  // Opens an existing, complete PDF (pages.cpp has checked the file and its %%EOF). On
  // failure returns null and says why in *error ("encrypted (a password is required)").
  std::unique_ptr<PdfDocument> (*open)(const std::filesystem::path& pdf, std::string* error);
};

inline constexpr const char* kPdfPluginFile = "librar_pdf.so";
inline constexpr const char* kPdfPluginEntry = "rar_pdf_plugin";

}  // namespace rar
