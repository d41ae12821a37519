// Similar-item retrieval: cover-page embeddings in an exact FAISS index (IndexFlatL2 over
// unit vectors, so L2 order is cosine order). The index is saved in the work dir under the
// hash of the embedder's fingerprint and every cover file, so it is rebuilt exactly when
// an input changes. FAISS itself is in the plugin librar_faiss.so (flat_index.hpp), loaded
// when the first index is built or read.
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/util.hpp"
#include "retrieval/flat_index.hpp"
#include "retrieval/internal.hpp"

namespace rar {
namespace {

using retrieval_detail::faiss_plugin;
using retrieval_detail::FlatIndex;

void normalize(std::vector<float>& v) {
  double sq = 0;
  for (float x : v) sq += static_cast<double>(x) * x;
  if (sq <= 0) return;  // a blank image stays the zero vector (distance 1 to every unit vector)
  const float inv = static_cast<float>(1.0 / std::sqrt(sq));
  for (float& x : v) x *= inv;
}

class FaissRetriever final : public Retriever {
 public:
  FaissRetriever(Corpus corpus, RetrievalOptions options, std::unique_ptr<Embedder> embedder)
      : corpus_(std::move(corpus)), options_(std::move(options)), embedder_(std::move(embedder)) {
    if (options_.query == RagQuery::text && !embedder_->supports_text())
      throw std::invalid_argument("the " + embedder_->name() +
                                  " embedder has no text encoder: use --rag-query overview");
    build_or_load();
  }

  std::string describe() const override {
    return embedder_->name() + "-faiss(query=" + to_string(options_.query) +
           ",filter=" + to_string(options_.filter) + ",indexed=" + std::to_string(rows_.size()) +
           ")";
  }

  std::string query_for(const ItemDocument& target) const override {
    if (options_.query == RagQuery::text)
      return fill_query_template(options_.query_template, target);
    if (target.overview_image.empty())
      throw DataError("item " + target.id +
                      ": field overview_image is empty; --rag-query overview needs the "
                      "item's parts-overview image");
    return target.overview_image.string();
  }

  std::vector<RetrievedItem> retrieve(const ItemDocument& target, std::size_t k) const override {
    const std::string query = query_for(target);
    std::vector<float> q = options_.query == RagQuery::text
                               ? text_embedding(query)
                               : embedder_->embed_images({query}).at(0);
    if (static_cast<int>(q.size()) != index_->dim())
      throw std::runtime_error("query embedding has " + std::to_string(q.size()) +
                               " dimensions, the index " + std::to_string(index_->dim()));
    normalize(q);
    const std::int64_t n = index_->size();
    std::vector<float> distances(n);
    std::vector<std::int64_t> labels(n);
    if (n > 0) index_->search(q.data(), n, distances.data(), labels.data());

    std::vector<RetrievedItem> hits;
    for (std::int64_t r = 0; r < n; ++r) {
      if (labels[r] < 0) continue;
      const std::size_t doc = rows_[labels[r]];
      const ItemDocument& d = corpus_[doc];
      if (d.id == target.id) continue;  // the target's own manual is never an example
      if (options_.filter == CategoryFilter::within && d.category != target.category) continue;
      RetrievedItem hit;
      hit.id = d.id;
      hit.doc = doc;
      hit.distance = distances[r];
      hit.score = 1.0 - distances[r] / 2.0;
      hit.pages = pages_of(d, options_.pages);
      hits.push_back(std::move(hit));
    }
    // FAISS breaks ties by insertion order; ids make the order independent of the corpus's.
    std::sort(hits.begin(), hits.end(), [](const RetrievedItem& a, const RetrievedItem& b) {
      return a.distance != b.distance ? a.distance < b.distance : a.id < b.id;
    });
    if (hits.size() > k) hits.resize(k);
    return hits;
  }

 private:
  // A text query's embedding, computed once per distinct text: the text query names only
  // the category, so 102 targets ask for about 6 texts, and each is a full CLIP text-encoder
  // pass (seconds with real weights on a CPU).
  std::vector<float> text_embedding(const std::string& text) const {
    {
      std::lock_guard lock(text_mu_);
      if (auto it = text_cache_.find(text); it != text_cache_.end()) return it->second;
    }
    std::vector<float> v = embedder_->embed_texts({text}).at(0);
    std::lock_guard lock(text_mu_);
    return text_cache_.emplace(text, std::move(v)).first->second;
  }

  void build_or_load() {
    // First, so that a missing plugin is reported before minutes of embedding.
    const retrieval_detail::FaissPluginTable& faiss = faiss_plugin();
    std::string key_material = embedder_->fingerprint() + "\n";
    std::vector<std::filesystem::path> covers;
    for (std::size_t i = 0; i < corpus_.size(); ++i) {
      const ItemDocument& d = corpus_[i];
      if (d.cover_image.empty() || !std::filesystem::is_regular_file(d.cover_image)) {
        rar::log::warn("item {}: no cover-page image{}; it cannot be retrieved by {}", d.id,
                       d.cover_image.empty() ? "" : " at " + d.cover_image.string(),
                       embedder_->name());
        continue;
      }
      rows_.push_back(i);
      covers.push_back(d.cover_image);
      key_material += d.id + "\t" + sha256_file(d.cover_image) + "\n";
    }
    const std::string key = sha256_hex(key_material).substr(0, 16);
    std::filesystem::path file;
    if (!options_.work_dir.empty()) {
      file = options_.work_dir / "retrieval" / (embedder_->name() + "-" + key + ".faiss");
      if (std::filesystem::is_regular_file(file)) {
        try {
          index_ = faiss.read_flat_l2(file);
        } catch (const std::exception& e) {
          rar::log::warn("{}: unreadable saved index ({}); rebuilding", file.string(), e.what());
        }
        if (index_ && index_->size() == static_cast<std::int64_t>(rows_.size())) {
          rar::log::debug("loaded {} ({} vectors)", file.string(), index_->size());
          return;
        }
        index_.reset();
      }
    }
    std::vector<std::vector<float>> vectors = embedder_->embed_images(covers);
    const int dim = vectors.empty() ? embedder_->dim() : static_cast<int>(vectors[0].size());
    index_ = faiss.make_flat_l2(dim);
    std::vector<float> flat;
    flat.reserve(vectors.size() * dim);
    for (auto& v : vectors) {
      normalize(v);
      flat.insert(flat.end(), v.begin(), v.end());
    }
    if (!vectors.empty()) index_->add(static_cast<std::int64_t>(vectors.size()), flat.data());
    if (file.empty()) return;
    std::filesystem::create_directories(file.parent_path());
    // A temporary name of this writer's own: parallel processes (tests sharing a work dir,
    // shards sharing one) may build the same index at once.
    const std::filesystem::path tmp =
        file.string() + fmt::format(".tmp.{}.{}", ::getpid(),
                                    std::hash<std::thread::id>{}(std::this_thread::get_id()));
    index_->write(tmp);
    std::filesystem::rename(tmp, file);
    nlohmann::json manifest = {{"version", 1},
                               {"embedder", embedder_->fingerprint()},
                               {"dim", dim},
                               {"items", nlohmann::json::array()}};
    for (std::size_t r = 0; r < rows_.size(); ++r)
      manifest["items"].push_back(
          {{"row", r}, {"id", corpus_[rows_[r]].id}, {"cover", covers[r].string()}});
    write_file_atomic(file.string() + ".json", manifest.dump(2) + "\n");
    rar::log::debug("built {} ({} vectors)", file.string(), index_->size());
  }

  Corpus corpus_;
  RetrievalOptions options_;
  std::unique_ptr<Embedder> embedder_;
  std::vector<std::size_t> rows_;  // index row -> corpus position
  std::unique_ptr<FlatIndex> index_;
  mutable std::mutex text_mu_;
  mutable std::map<std::string, std::vector<float>> text_cache_;
};

}  // namespace

std::unique_ptr<Retriever> make_faiss_retriever(const Corpus& corpus,
                                                const RetrievalOptions& options,
                                                std::unique_ptr<Embedder> embedder) {
  return std::make_unique<FaissRetriever>(corpus, options, std::move(embedder));
}

}  // namespace rar
