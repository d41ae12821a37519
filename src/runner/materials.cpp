// MaterialSource over the assets stage (pages, overviews) and the retrieval stage (BM25
// document retrieval, FAISS example retrieval).
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <utility>

#include "rar/assets.hpp"
#include "rar/log.hpp"
#include "rar/plugin.hpp"
#include "rar/retrieval.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;

// The page-rendering threads of one MaterialSource, shared by everyone who asks it for
// pages (the runner's workers): a render takes the threads free at that moment and gives
// them back after; one that finds none renders on its own thread rather than wait, so an
// item whose pages are cached is never held up. N workers rendering at once therefore use
// at most budget + N - 1 threads, not N times the budget.
class RenderBudget {
 public:
  explicit RenderBudget(unsigned threads) : free_(std::max(1u, threads)) {}

  // The threads taken, at least one, until the lease ends.
  class Lease {
   public:
    explicit Lease(RenderBudget& budget) : budget_(budget) {
      std::lock_guard lock(budget_.mu_);
      taken_ = std::exchange(budget_.free_, 0u);
    }
    ~Lease() {
      std::lock_guard lock(budget_.mu_);
      budget_.free_ += taken_;
    }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    unsigned threads() const { return std::max(1u, taken_); }

   private:
    RenderBudget& budget_;
    unsigned taken_;
  };

 private:
  std::mutex mu_;
  unsigned free_;
};

class StageMaterials : public MaterialSource {
 public:
  StageMaterials(const Dataset& dataset, MaterialOptions options)
      : dataset_(dataset),
        options_(std::move(options)),
        render_budget_(options_.render_workers ? options_.render_workers
                                               : std::thread::hardware_concurrency()) {}
  // The files made or found are added to the work-dir index once, at the end.
  ~StageMaterials() override {
    if (made_.empty()) return;
    try {
      update_work_index(options_.work_dir, made_);
    } catch (const std::exception& e) {
      rar::log::warn("work-dir index not updated: {}", e.what());
    }
  }

  fs::path overview_image(const Item& item) override {
    Entry& e = entry(item);
    std::lock_guard lock(e.mu);
    if (!e.overview_done) {
      PartsOverview o = render_parts_overview(item, options_.work_dir);
      // Placeholder tiles were warned about when the overview was drawn (`prepare` lists
      // them again, `dataset validate` names the files); a cached one does not repeat them.
      for (const std::string& w : o.warnings)
        rar::log::at(o.cached ? rar::log::Level::kDebug : rar::log::Level::kWarn, "{}", w);
      e.overview = o.image;
      e.overview_done = true;
      if (!o.image.empty()) remember(item, [&](WorkIndexEntry& w) { w.overview = o.image; });
    }
    if (e.overview.empty())
      throw MissingMaterial(item.id() + ": no parts overview could be rendered");
    return e.overview;
  }

  std::vector<fs::path> manual_pages(const Item& item) override {
    const ManualPages& pages = rendered(item);
    std::vector<fs::path> out;
    for (const ManualPage& p : pages.pages) out.push_back(p.image);
    if (out.empty()) {
      std::string why = pages.errors.empty() ? "it has no manual" : pages.errors.front();
      throw MissingMaterial(item.id() + ": no manual pages (" + why + ")");
    }
    return out;
  }

  void prepare(const MethodConfig& config) override {
    const MethodSpec* spec = find_method(config.method);
    if (!spec) return;
    if (spec->uses_document_retrieval) bm25();
    if (spec->uses_example_retrieval) faiss(config.scope);
  }

  RetrievalHit find_manual(const Item& target) override {
    auto hits = bm25().retrieve(document(target, false), 1);
    if (hits.empty()) return {};
    return {dataset_.find(hits.front().id), hits.front().score, hits.front().distance, "bm25"};
  }

  std::vector<RetrievalHit> similar_items(const Item& target, int k,
                                          RetrievalScope scope) override {
    const Retriever& retriever = faiss(scope);
    ItemDocument query = document(target, true);
    if (options_.rag_query == "overview") query.overview_image = overview_image(target);
    std::vector<RetrievalHit> out;
    for (const RetrievedItem& hit : retriever.retrieve(query, static_cast<std::size_t>(k)))
      if (const Item* item = dataset_.find(hit.id))
        out.push_back({item, hit.score, hit.distance, options_.rag_retriever});
    return out;
  }

 private:
  struct Entry {
    std::mutex mu;
    bool pages_done = false, overview_done = false;
    ManualPages pages;
    fs::path overview;
  };

  Entry& entry(const Item& item) {
    std::lock_guard lock(mu_);
    auto& e = entries_[item.id()];
    if (!e) e = std::make_unique<Entry>();
    return *e;
  }

  const ManualPages& rendered(const Item& item) {
    Entry& e = entry(item);
    std::lock_guard lock(e.mu);
    if (!e.pages_done) {
      PageRenderOptions o;
      o.dpi = options_.dpi;
      RenderBudget::Lease threads(render_budget_);
      o.workers = threads.threads();
      e.pages = render_manual_pages(item, options_.work_dir, o);
      for (const std::string& err : e.pages.errors) rar::log::warn("{}", err);
      e.pages_done = true;
      if (!e.pages.pages.empty())
        remember(item, [&](WorkIndexEntry& w) {
          w.pages.clear();
          for (const ManualPage& p : e.pages.pages) w.pages.push_back(p.image);
        });
    }
    return e.pages;
  }

  // A retrieval document; with_pages renders the item's pages for its cover and texts.
  ItemDocument document(const Item& item, bool with_pages) {
    ItemDocument d;
    d.id = item.id();
    d.category = item.category;
    d.name = item.name;
    if (with_pages) {
      const ManualPages& p = rendered(item);
      d.page_count = static_cast<int>(p.pages.size());
      for (const ManualPage& page : p.pages) d.page_texts.push_back(page.text);
      if (const ManualPage* cover = p.cover()) d.cover_image = cover->image;
    }
    return d;
  }

  const Retriever& bm25() {
    std::call_once(bm25_once_, [&] {
      RetrievalOptions o;
      o.method = "bm25";
      o.pages = PageScope::all;
      bm25_ = make_retriever(corpus(false), o);
    });
    return *bm25_;
  }

  // The FAISS retriever of one scope, built once. A failure is a SetupError naming the
  // flags; std::call_once tries again on the next call, so a resumed run asks again.
  const Retriever& faiss(RetrievalScope scope) {
    auto& slot = scope == RetrievalScope::kWithin ? faiss_within_ : faiss_cross_;
    auto& once = scope == RetrievalScope::kWithin ? within_once_ : cross_once_;
    std::call_once(once, [&] {
      RetrievalOptions o;
      o.method = options_.rag_retriever;
      o.pages = PageScope::all;
      o.query = parse_rag_query(options_.rag_query);
      o.query_template = options_.clip_query_template;
      o.filter = scope == RetrievalScope::kWithin ? CategoryFilter::within : CategoryFilter::cross;
      o.work_dir = options_.work_dir;  // the retrieval stage adds its own retrieval/
      o.clip_model = options_.clip_model.empty() ? default_clip_model_path() : options_.clip_model;
      o.clip_vocab = options_.clip_vocab.empty() ? default_clip_vocab_path() : options_.clip_vocab;
      std::error_code ec;
      // Checked before the corpus is rendered, so that a wrong path fails in a moment.
      const RetrieverSpec* spec = find_retriever(o.method);
      if (spec && spec->needs_weights) {
        try {
          require_clip_runtime();  // a build without -DRAR_WITH_CLIP: names the command
        } catch (const plugin::LoadError& e) {
          throw SetupError(std::string("rag-images (--rag-retriever ") + o.method +
                           "; --rag-retriever thumbnail needs no libtorch): " + e.what());
        }
      }
      if (spec && spec->needs_weights && !std::filesystem::is_regular_file(o.clip_model, ec))
        throw SetupError("rag-images uses --rag-retriever clip, whose checkpoint " +
                         o.clip_model.string() + " does not exist (" +
                         (options_.clip_model.empty()
                              ? "the default: $RAR_CLIP_MODEL, else rar-clip/"
                              : "--clip-model") +
                         "); fetch it with tools/fetch-clip.sh, give --clip-model FILE, or use "
                         "--rag-retriever thumbnail (weights-free, not CLIP)");
      try {
        slot = make_retriever(corpus(true), o);
      } catch (const std::exception& e) {
        throw SetupError(std::string("rag-images (--rag-retriever ") + o.method + "): " + e.what());
      }
    });
    return *slot;
  }

  Corpus corpus(bool with_pages) {
    Corpus c;
    for (const Item& item : dataset_.items()) c.push_back(document(item, with_pages));
    return c;
  }

  template <class F>
  void remember(const Item& item, F&& fill) {
    std::lock_guard lock(mu_);
    fill(made_[item.id()]);
  }

  std::once_flag bm25_once_, within_once_, cross_once_;
  std::unique_ptr<Retriever> bm25_, faiss_within_, faiss_cross_;

  const Dataset& dataset_;
  MaterialOptions options_;
  RenderBudget render_budget_;
  std::mutex mu_;
  std::unordered_map<std::string, std::unique_ptr<Entry>> entries_;
  WorkIndex made_;  // guarded by mu_
};

}  // namespace

std::unique_ptr<MaterialSource> make_stage_materials(const Dataset& dataset,
                                                     const MaterialOptions& options) {
  return std::make_unique<StageMaterials>(dataset, options);
}

}  // namespace rar
