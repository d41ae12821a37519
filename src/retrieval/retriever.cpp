// The retriever factory, the BM25 retriever, flag parsing and default file locations.
#include <algorithm>
#include <cstdlib>
#include <stdexcept>

#include "rar/dataset.hpp"
#include "rar/template.hpp"
#include "rar/util.hpp"
#include "retrieval/internal.hpp"

namespace rar {
namespace {

template <typename E, std::size_t N>
E parse_enum(const std::string& s, const char* what, const std::pair<const char*, E> (&names)[N]) {
  std::string accepted;
  for (const auto& [name, value] : names) {
    if (s == name) return value;
    accepted += accepted.empty() ? name : std::string(" | ") + name;
  }
  throw std::invalid_argument(std::string(what) + ": \"" + s + "\" is not one of " + accepted);
}

const std::pair<const char*, PageScope> kPageScopes[] = {{"cover", PageScope::cover},
                                                         {"all", PageScope::all}};
const std::pair<const char*, Bm25Field> kFields[] = {
    {"meta", Bm25Field::meta}, {"text", Bm25Field::text}, {"both", Bm25Field::both}};
const std::pair<const char*, RagQuery> kQueries[] = {{"text", RagQuery::text},
                                                     {"overview", RagQuery::overview}};
const std::pair<const char*, CategoryFilter> kFilters[] = {{"within", CategoryFilter::within},
                                                           {"cross", CategoryFilter::cross}};

template <typename E, std::size_t N>
const char* name_of(E v, const std::pair<const char*, E> (&names)[N]) {
  for (const auto& [name, value] : names)
    if (value == v) return name;
  return "?";
}

std::string meta_text(const ItemDocument& d) { return d.category + " " + d.name; }

class Bm25Retriever final : public Retriever {
 public:
  Bm25Retriever(Corpus corpus, const RetrievalOptions& options)
      : corpus_(std::move(corpus)),
        options_(options),
        index_(documents(corpus_, options_.field), options_.k1, options_.b) {}

  std::string describe() const override {
    return std::string("bm25(field=") + to_string(options_.field) + ",k1=" + format(options_.k1) +
           ",b=" + format(options_.b) + ")";
  }

  std::string query_for(const ItemDocument& target) const override { return meta_text(target); }

  std::vector<RetrievedItem> retrieve(const ItemDocument& target, std::size_t k) const override {
    std::vector<RetrievedItem> hits;
    for (const auto& [doc, score] : index_.rank(bm25_tokenize(query_for(target)))) {
      if (score <= 0) continue;  // no query term in the document: not retrieved
      RetrievedItem hit;
      hit.id = corpus_[doc].id;
      hit.doc = doc;
      hit.score = score;
      hit.pages = pages_of(corpus_[doc], options_.pages);
      hits.push_back(std::move(hit));
    }
    std::sort(hits.begin(), hits.end(), [](const RetrievedItem& a, const RetrievedItem& b) {
      return a.score != b.score ? a.score > b.score : a.id < b.id;
    });
    if (hits.size() > k) hits.resize(k);
    return hits;
  }

 private:
  static std::string format(double v) {
    std::string s = std::to_string(v);
    s.erase(s.find_last_not_of('0') + 1);
    if (s.back() == '.') s.pop_back();
    return s;
  }

  static std::vector<std::vector<std::string>> documents(const Corpus& corpus, Bm25Field field) {
    if (field != Bm25Field::meta &&
        std::none_of(corpus.begin(), corpus.end(),
                     [](const ItemDocument& d) { return !d.page_texts.empty(); }))
      throw DataError(std::string("BM25 field ") + to_string(field) +
                      ": no item of the corpus has page text (ItemDocument::page_texts); "
                      "prepare the manuals' pages first");
    std::vector<std::vector<std::string>> docs;
    for (const ItemDocument& d : corpus) {
      std::vector<std::string> tokens;
      if (field != Bm25Field::text) tokens = bm25_tokenize(meta_text(d));
      if (field != Bm25Field::meta)
        for (const std::string& page : d.page_texts) {
          auto t = bm25_tokenize(page);
          tokens.insert(tokens.end(), t.begin(), t.end());
        }
      docs.push_back(std::move(tokens));
    }
    return docs;
  }

  Corpus corpus_;
  RetrievalOptions options_;
  Bm25Index index_;
};

std::filesystem::path env_path(const char* name) {
  const char* v = std::getenv(name);
  return v && *v ? std::filesystem::path(v) : std::filesystem::path();
}

std::filesystem::path clip_dir() {
  auto dir = env_path("RAR_CLIP_DIR");
  return dir.empty() ? std::filesystem::path("rar-clip") : dir;
}

}  // namespace

PageScope parse_page_scope(const std::string& s) { return parse_enum(s, "--pages", kPageScopes); }
Bm25Field parse_bm25_field(const std::string& s) { return parse_enum(s, "--field", kFields); }
RagQuery parse_rag_query(const std::string& s) { return parse_enum(s, "--rag-query", kQueries); }
CategoryFilter parse_category_filter(const std::string& s) {
  return parse_enum(s, "--filter", kFilters);
}
const char* to_string(PageScope v) { return name_of(v, kPageScopes); }
const char* to_string(Bm25Field v) { return name_of(v, kFields); }
const char* to_string(RagQuery v) { return name_of(v, kQueries); }
const char* to_string(CategoryFilter v) { return name_of(v, kFilters); }

std::vector<int> pages_of(const ItemDocument& doc, PageScope scope) {
  std::vector<int> pages;
  const int n = scope == PageScope::cover ? std::min(doc.page_count, 1) : doc.page_count;
  for (int p = 0; p < n; ++p) pages.push_back(p);
  return pages;
}

namespace {

std::unique_ptr<Retriever> make_bm25(const Corpus& corpus, const RetrievalOptions& options) {
  return std::make_unique<Bm25Retriever>(corpus, options);
}

std::unique_ptr<Retriever> make_clip(const Corpus& corpus, const RetrievalOptions& options) {
  return make_faiss_retriever(
      corpus, options,
      make_clip_embedder(options.clip_model, options.clip_vocab, options.work_dir));
}

std::unique_ptr<Retriever> make_thumbnail(const Corpus& corpus, const RetrievalOptions& options) {
  return make_faiss_retriever(corpus, options, make_thumbnail_embedder(options.thumbnail_side));
}

}  // namespace

const std::vector<RetrieverSpec>& retriever_registry() {
  static const std::vector<RetrieverSpec> registry = {
      {"bm25", "the target's manual by Okapi BM25 over \"Category name\" or page text", false,
       false, make_bm25},
      {"clip", "similar items by CLIP ViT-B/32 cover embeddings in FAISS", true, true, make_clip},
      {"thumbnail", "similar items by grey cover thumbnails in FAISS (weights-free, not CLIP)",
       true, false, make_thumbnail},
  };
  return registry;
}

const RetrieverSpec* find_retriever(const std::string& name) {
  for (const RetrieverSpec& r : retriever_registry())
    if (r.name == name) return &r;
  return nullptr;
}

std::vector<std::string> retriever_names(bool examples_only) {
  std::vector<std::string> out;
  for (const RetrieverSpec& r : retriever_registry())
    if (!examples_only || r.examples) out.push_back(r.name);
  return out;
}

std::unique_ptr<Retriever> make_retriever(const Corpus& corpus, const RetrievalOptions& given) {
  const RetrieverSpec* spec = find_retriever(given.method);
  if (!spec) {
    std::string names;
    for (const std::string& n : retriever_names()) names += (names.empty() ? "" : " | ") + n;
    throw std::invalid_argument("retrieval method \"" + given.method + "\" is not one of " + names);
  }
  if (!spec->examples) return spec->make(corpus, given);
  RetrievalOptions options = given;
  if (options.query == RagQuery::text) {
    std::string name = "the text-query template (--query-template)";
    if (options.query_template.empty()) {
      const std::filesystem::path file = default_clip_query_template_path();
      try {
        options.query_template = read_file(file);
      } catch (const std::exception& e) {
        throw DataError("text-query template " + file.string() + ": " + e.what() +
                        " (set $RAR_PROMPTS_DIR or give --query-template)");
      }
      name = "text-query template " + file.string();
    }
    // A placeholder other than {{category}} and {{name}} fails here, before any embedding.
    fill_query_template(options.query_template, ItemDocument{}, name);
  }
  return spec->make(corpus, options);
}

std::filesystem::path default_clip_query_template_path() {
  return default_prompts_dir() / "clip_query.txt";
}

std::string fill_query_template(const std::string& tmpl, const ItemDocument& target,
                                const std::string& template_name) {
  std::string out =
      render_template(template_name, tmpl, {{"category", target.category}, {"name", target.name}});
  // Template files end with a newline; the query is the text on its line.
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

std::filesystem::path default_clip_vocab_path() {
  auto v = env_path("RAR_CLIP_VOCAB");
  return v.empty() ? clip_dir() / "bpe_simple_vocab_16e6.txt.gz" : v;
}

std::filesystem::path default_clip_model_path() {
  auto m = env_path("RAR_CLIP_MODEL");
  return m.empty() ? clip_dir() / "ViT-B-32.pt" : m;
}

}  // namespace rar
