// Manual pages: the cache, the job list and the workers; opening, rasterizing and reading
// a PDF is poppler's work, in the plugin librar_pdf.so (pdf_poppler.cpp), loaded only when
// a page has to be rendered or counted (a fully cached item never loads it).
//
// All pages of all requested manuals form one job list served by a fixed number of
// workers. Jobs are ordered manual by manual, so a worker usually renders consecutive pages
// of the same PDF and opens each document about once per worker (poppler documents are not
// shared between threads).
#include <atomic>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#include "assets/pdf_plugin.hpp"
#include "rar/assets.hpp"
#include "rar/file_hashes.hpp"
#include "rar/image.hpp"
#include "rar/log.hpp"
#include "rar/util.hpp"

namespace fs = std::filesystem;

namespace rar {

namespace {

// Bumped whenever rendering settings change, so old cache entries are not reused.
constexpr int kPagesCacheVersion = 1;

const PdfPlugin& pdf_plugin() {
  static const PdfPlugin& plugin =
      plugin::load<PdfPlugin>(kPdfPluginFile, kPdfPluginEntry, "reading manual PDFs");
  return plugin;
}

// A PDF ends with "%%EOF" (ISO 32000-1, 7.5.5). poppler silently rebuilds the xref of a
// truncated file and renders whatever survives, which would hand the VLM half a manual;
// we refuse such files instead.
bool has_eof_marker(const fs::path& pdf) {
  std::ifstream in(pdf, std::ios::binary | std::ios::ate);
  if (!in) return false;
  const std::streamoff size = in.tellg();
  const std::streamoff tail = std::min<std::streamoff>(size, 1024);
  std::string buf(static_cast<std::size_t>(tail), '\0');
  in.seekg(size - tail);
  in.read(buf.data(), tail);
  return buf.find("%%EOF") != std::string::npos;
}

struct OpenedPdf {
  std::unique_ptr<PdfDocument> doc;
  std::string error;  // empty when doc is usable
};

OpenedPdf open_pdf(const fs::path& pdf) {
  OpenedPdf out;
  std::error_code ec;
  if (!fs::is_regular_file(pdf, ec)) {
    out.error = "file not found";
    return out;
  }
  if (!has_eof_marker(pdf)) {
    out.error = "truncated or not a PDF (no %%EOF marker at the end)";
    return out;
  }
  out.doc = pdf_plugin().open(pdf, &out.error);
  return out;
}

const char* extension(ImageFormat f) { return f == ImageFormat::png ? ".png" : ".jpg"; }

std::string page_stem(int page) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "page-%03d", page + 1);
  return buf;
}

// One manual of one item, as far as the cache and the renderer are concerned.
struct ManualJob {
  std::size_t item = 0;  // index into the result vector
  int manual = 0;
  fs::path pdf;
  fs::path dir;       // cache dir for this PDF and these options
  fs::path work_dir;  // for the thumbnail cache (rar::cache_thumbnail)
  std::string sha256;
  int pages = 0;
  std::vector<ManualPage> rendered;  // filled by the workers, one slot per page
  std::mutex error_mutex;
  std::string error;  // first failure while rendering
  bool cached = false;
  const ManualJob* same_as = nullptr;  // an identical PDF queued earlier in this call
};

fs::path cache_dir(const fs::path& work, const std::string& sha, const PageRenderOptions& o) {
  std::string name =
      sha.substr(0, 16) + "-" + std::to_string(o.dpi) + "dpi-" + image_format_name(o.format);
  if (o.format == ImageFormat::jpeg) name += "-q" + std::to_string(o.jpeg_quality);
  return work / "pages" / name;
}

// Reads a complete cache entry; false when absent, from another version or incomplete.
bool load_manifest(ManualJob& job) {
  const fs::path manifest = job.dir / "manifest.json";
  std::error_code ec;
  if (!fs::exists(manifest, ec)) return false;
  try {
    const auto j = nlohmann::json::parse(read_file(manifest));
    if (j.at("version").get<int>() != kPagesCacheVersion ||
        j.at("pdf_sha256").get<std::string>() != job.sha256)
      return false;
    std::vector<ManualPage> pages;
    for (const auto& p : j.at("pages")) {
      ManualPage page;
      page.pdf = job.pdf;
      page.manual = job.manual;
      page.page_in_pdf = p.at("page").get<int>();
      page.image = job.dir / p.at("image").get<std::string>();
      page.text_file = job.dir / p.at("text").get<std::string>();
      page.width = p.at("width").get<int>();
      page.height = p.at("height").get<int>();
      if (!fs::exists(page.image, ec)) return false;
      page.text = read_file(page.text_file);
      pages.push_back(std::move(page));
    }
    if (pages.empty()) return false;
    job.pages = static_cast<int>(pages.size());
    job.rendered = std::move(pages);
    return true;
  } catch (const std::exception& e) {
    rar::log::debug("ignoring unusable page cache {}: {}", manifest.string(), e.what());
    return false;
  }
}

void write_manifest(const ManualJob& job, const PageRenderOptions& o) {
  nlohmann::json pages = nlohmann::json::array();
  for (const auto& p : job.rendered)
    pages.push_back({{"page", p.page_in_pdf},
                     {"image", p.image.filename().string()},
                     {"text", p.text_file.filename().string()},
                     {"width", p.width},
                     {"height", p.height}});
  const nlohmann::json j = {{"version", kPagesCacheVersion},
                            {"pdf", job.pdf.string()},
                            {"pdf_sha256", job.sha256},
                            {"dpi", o.dpi},
                            {"format", image_format_name(o.format)},
                            {"pages", pages}};
  write_file_atomic(job.dir / "manifest.json", j.dump(1));
}

// Renders one page into the job's cache dir. Throws on failure.
ManualPage render_page(const PdfDocument& doc, const ManualJob& job, int page_no,
                       const PageRenderOptions& o) {
  PdfDocument::Page page = doc.render_page(page_no, o.dpi, o.format, o.jpeg_quality);
  ManualPage out;
  out.pdf = job.pdf;
  out.manual = job.manual;
  out.page_in_pdf = page_no;
  out.width = page.width;
  out.height = page.height;
  out.image = job.dir / (page_stem(page_no) + extension(o.format));
  out.text_file = job.dir / (page_stem(page_no) + ".txt");
  out.text = std::move(page.text);
  write_file_atomic(out.image, page.image);
  write_file_atomic(out.text_file, out.text);
  // Its `rar-eval view` thumbnail now, from the bytes in hand, rather than decoding the
  // file again at view time. A failure costs only the thumbnail, which view makes then.
  try {
    cache_thumbnail(job.work_dir, page.image, out.image.string());
  } catch (const std::exception& e) {
    rar::log::debug("{}: no thumbnail: {}", out.image.string(), e.what());
  }
  return out;
}

struct PageTask {
  ManualJob* job;
  int page;
};

struct Progress {
  std::mutex mutex;
  int done = 0;
};

bool has_failed(ManualJob& job) {
  std::lock_guard<std::mutex> lock(job.error_mutex);
  return !job.error.empty();
}

// Each worker keeps the document it used last; tasks come manual by manual. Once a page
// of a manual fails the manual is reported whole, so its remaining pages are skipped.
void run_worker(const std::vector<PageTask>& tasks, std::atomic<std::size_t>& next,
                const PageRenderOptions& o, Progress& progress) {
  const ManualJob* open_job = nullptr;
  std::unique_ptr<PdfDocument> doc;
  for (std::size_t i; (i = next.fetch_add(1)) < tasks.size();) {
    ManualJob& job = *tasks[i].job;
    try {
      if (!has_failed(job)) {
        if (open_job != &job) {
          OpenedPdf opened = open_pdf(job.pdf);
          if (!opened.doc) throw std::runtime_error(opened.error);
          doc = std::move(opened.doc);
          open_job = &job;
        }
        job.rendered[tasks[i].page] = render_page(*doc, job, tasks[i].page, o);
      }
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(job.error_mutex);
      if (job.error.empty()) job.error = e.what();
    }
    if (o.on_page) {
      std::lock_guard<std::mutex> lock(progress.mutex);
      o.on_page(++progress.done, static_cast<int>(tasks.size()));
    }
  }
}

std::string describe(const ManualJob& job, const std::string& item, const std::string& what) {
  return item + ": manual " + job.pdf.string() + ": " + what;
}

}  // namespace

const char* image_format_name(ImageFormat f) { return f == ImageFormat::png ? "png" : "jpeg"; }

ImageFormat parse_image_format(const std::string& s) {
  if (s == "png") return ImageFormat::png;
  if (s == "jpeg" || s == "jpg") return ImageFormat::jpeg;
  throw std::invalid_argument("unknown image format '" + s + "' (expected png or jpeg)");
}

const ManualPage* ManualPages::cover() const {
  for (const auto& p : pages)
    if (p.manual == 0 && p.page_in_pdf == 0) return &p;
  return nullptr;
}

int pdf_page_count(const fs::path& pdf) {
  OpenedPdf opened = open_pdf(pdf);
  if (!opened.doc) throw std::runtime_error(pdf.string() + ": " + opened.error);
  return opened.doc->pages();
}

std::vector<ManualPages> render_manual_pages(const std::vector<const Item*>& items,
                                             const fs::path& work_dir,
                                             const PageRenderOptions& options) {
  if (options.dpi < 10 || options.dpi > 1200)
    throw std::invalid_argument("dpi must be in [10, 1200], got " + std::to_string(options.dpi));
  std::vector<ManualPages> results(items.size());
  std::vector<std::unique_ptr<ManualJob>> jobs;
  std::vector<PageTask> tasks;
  std::map<fs::path, const ManualJob*> queued;  // cache dir -> the job rendering it

  // Plan: hash every manual, take complete cache entries, queue the rest page by page.
  for (std::size_t it = 0; it < items.size(); ++it) {
    const Item& item = *items[it];
    results[it].item = item.id();
    if (item.assets.manuals.empty())
      results[it].errors.push_back(item.id() + ": no manual PDF in the dataset");
    for (std::size_t k = 0; k < item.assets.manuals.size(); ++k) {
      auto job = std::make_unique<ManualJob>();
      job->item = it;
      job->manual = static_cast<int>(k);
      job->pdf = item.assets.manuals[k];
      std::error_code ec;
      if (!fs::is_regular_file(job->pdf, ec)) {
        results[it].errors.push_back(describe(*job, item.id(), "file not found"));
        continue;
      }
      try {
        job->sha256 = FileHashCache::of_work_dir(work_dir).sha256(job->pdf);
      } catch (const std::exception& e) {
        results[it].errors.push_back(describe(*job, item.id(), "cannot be read"));
        continue;
      }
      job->dir = cache_dir(work_dir, job->sha256, options);
      job->work_dir = work_dir;
      // The same bytes under two items (the corpus has such copies) render once.
      if (auto q = queued.find(job->dir); q != queued.end()) {
        job->same_as = q->second;
      } else if (load_manifest(*job)) {
        job->cached = true;
      } else {
        OpenedPdf opened = open_pdf(job->pdf);
        if (!opened.doc) {
          results[it].errors.push_back(describe(*job, item.id(), opened.error));
          continue;
        }
        job->pages = opened.doc->pages();
        job->rendered.resize(static_cast<std::size_t>(job->pages));
        for (int p = 0; p < job->pages; ++p) tasks.push_back({job.get(), p});
        queued.emplace(job->dir, job.get());
      }
      jobs.push_back(std::move(job));
    }
  }

  if (!tasks.empty()) {
    fs::create_directories(work_dir / "pages");
    unsigned workers = options.workers ? options.workers : std::thread::hardware_concurrency();
    workers = std::max(1u, std::min<unsigned>(workers, static_cast<unsigned>(tasks.size())));
    std::atomic<std::size_t> next{0};
    Progress progress;
    parallel_for(workers, workers,
                 [&](std::size_t) { run_worker(tasks, next, options, progress); });
  }

  // Collect in item and manual order; a manual with any failed page is reported whole.
  for (auto& job : jobs) {
    ManualPages& r = results[job->item];
    if (job->same_as) {
      job->error = job->same_as->error;
      job->pages = job->same_as->pages;
      job->rendered = job->same_as->rendered;
      for (auto& page : job->rendered) {
        page.pdf = job->pdf;
        page.manual = job->manual;
      }
      job->cached = true;  // served from files this call rendered for the twin
    }
    if (!job->error.empty()) {
      r.errors.push_back(describe(*job, r.item, job->error));
      continue;
    }
    if (!job->cached) write_manifest(*job, options);
    for (auto& page : job->rendered) {
      page.index = static_cast<int>(r.pages.size());
      r.pages.push_back(page);
    }
    (job->cached ? r.cached : r.rendered) += job->pages;
  }
  if (items.size() > 1) FileHashCache::of_work_dir(work_dir).save();  // one item: at exit
  return results;
}

ManualPages render_manual_pages(const Item& item, const fs::path& work_dir,
                                const PageRenderOptions& options) {
  return render_manual_pages(std::vector<const Item*>{&item}, work_dir, options).front();
}

}  // namespace rar
