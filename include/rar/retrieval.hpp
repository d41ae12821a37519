// Retrieval: which documents a prediction method gets to see for a target item.
//
// The paper's two strategies sit behind one interface, chosen by name (like FAISS's index
// factory):
//   "bm25"       Okapi BM25 over per-item documents; the query is the target's
//                "Category name". Finds the target's own manual (Cover Page, Full Manual).
//   "clip"       CLIP ViT-B/32 (libtorch, OpenAI's TorchScript checkpoint) embeddings of
//                every item's cover page in an exact FAISS IndexFlatL2; the query is a text
//                embedding of a template or the image embedding of the target's parts
//                overview. Finds k similar items, never the target (RAG with Images).
//   "thumbnail"  the same FAISS search over a weights-free grey-level thumbnail vector.
//                It is NOT CLIP: it exists so that image retrieval runs without weights,
//                and no CLIP figure may come from it. Only the `overview` query works.
//
// The caller fills the corpus (one ItemDocument per item, from the assets stage), so this
// stage does not render or parse anything itself. Typical use by the methods stage:
//
//   RetrievalOptions o;  o.method = "bm25";  o.pages = PageScope::cover;
//   auto bm25 = make_retriever(corpus, o);
//   RetrievedItem manual = bm25->retrieve(target, 1).at(0);   // Cover Page: pages == {0}
//
//   o.method = "clip";  o.pages = PageScope::all;  o.work_dir = work;  ...
//   auto similar = make_retriever(corpus, o)->retrieve(target, 3);  // RAG with Images
//
// Every ranking is deterministic: equal scores are ordered by item id.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace rar {

// ---------------------------------------------------------------------------------------
// Corpus

// What retrieval knows about one item. Pages are numbered 0.. across all of the item's
// manuals in order (0.pdf first), as the assets stage numbers them; page 0 is the cover.
struct ItemDocument {
  std::string id;        // "Category/name"
  std::string category;  // "Chair"
  std::string name;      // "applaro_2"
  static constexpr int kUnknownPageCount = -1;
  int page_count = 0;  // pages of all its manuals; 0 when it has no readable manual;
                       // kUnknownPageCount when nobody counted (see item_document)
  std::vector<std::string> page_texts;   // extracted text per page (BM25 `text` field)
  std::filesystem::path cover_image;     // page 0 rendered; empty when unavailable
  std::filesystem::path overview_image;  // labelled parts overview; empty when unavailable
};
using Corpus = std::vector<ItemDocument>;

struct Item;           // rar/dataset.hpp
struct ManualPages;    // rar/assets.hpp
struct PartsOverview;  // rar/assets.hpp

// An item's document from what the assets stage made. Without `pages` (nullptr) only the
// meta fields are filled, no file is opened and page_count is kUnknownPageCount (the
// caller may set it from manifest_page_counts); with them, page texts, page count and the
// cover image too. When 0.pdf is unreadable page 0 is the first readable page and
// cover_image stays empty. `overview` may be nullptr.
ItemDocument item_document(const Item& item, const ManualPages* pages = nullptr,
                           const PartsOverview* overview = nullptr);

// Each item's page count from the page manifests that `rar-eval prepare` (the assets
// stage) wrote under <work_dir>/pages, at any DPI or format, WITHOUT opening a PDF: a
// manual's manifest is found by the manual's SHA-256, kept in
// <work_dir>/file-hashes.json by (path, size, mtime, inode), so a warm call
// reads that file and the manifests only (a manual not seen before is hashed once).
// kUnknownPageCount for an item with no manual, or when any of its manuals has no
// manifest (its pages were never prepared) or cannot be read; all unknown for an empty
// work_dir. Never throws for bad files.
std::vector<int> manifest_page_counts(const std::vector<const Item*>& items,
                                      const std::filesystem::path& work_dir);

// Each item's pages as `rar-eval prepare` left them in <work_dir>/pages at `dpi` (PNG):
// page texts read from their text files, image paths, cover first, found like
// manifest_page_counts by the manuals' cached SHA-256 — no PDF is opened or hashed on a
// warm call. nullopt for an item unless every one of its manuals has a complete entry
// there; the caller renders those with render_manual_pages (the assets stage owns the
// page cache and its format, and only its version 1 is read here).
std::vector<std::optional<ManualPages>> prepared_manual_pages(const std::vector<const Item*>& items,
                                                              const std::filesystem::path& work_dir,
                                                              int dpi);

// The corpus of `items` as a retriever reads it, preparing only what it needs: without
// pages (BM25 on names) no PDF is opened and page counts come from the page manifests;
// with them, page texts and cover images come from the page cache `prepare` filled at
// `dpi`, and only the items missing there are rendered (render_manual_pages, `workers`
// threads). An unreadable manual is warned about and its item keeps what could be read.
Corpus prepared_corpus(const std::vector<const Item*>& items, const std::filesystem::path& work_dir,
                       bool with_pages, int dpi = 100, unsigned workers = 0);

// ---------------------------------------------------------------------------------------
// Retrievers

enum class PageScope { cover, all };          // which pages of a retrieved item are handed on
enum class Bm25Field { meta, text, both };    // meta = "Category name"; text = page texts
enum class RagQuery { text, overview };       // text template, or the target's overview image
enum class CategoryFilter { within, cross };  // same category as the target, or any

// Parse flag values; throw std::invalid_argument naming the accepted values.
PageScope parse_page_scope(const std::string& s);            // "cover" | "all"
Bm25Field parse_bm25_field(const std::string& s);            // "meta" | "text" | "both"
RagQuery parse_rag_query(const std::string& s);              // "text" | "overview"
CategoryFilter parse_category_filter(const std::string& s);  // "within" | "cross"
const char* to_string(PageScope v);
const char* to_string(Bm25Field v);
const char* to_string(RagQuery v);
const char* to_string(CategoryFilter v);

struct RetrievalOptions {
  std::string method = "bm25";  // "bm25" | "clip" | "thumbnail"
  PageScope pages = PageScope::all;

  // bm25
  Bm25Field field = Bm25Field::meta;
  double k1 = 1.5;
  double b = 0.75;

  // clip / thumbnail (FAISS)
  RagQuery query = RagQuery::text;
  CategoryFilter filter = CategoryFilter::within;
  std::string query_template;        // text query ({{category}}, {{name}}); empty = the
                                     // default file (default_clip_query_template_path())
  std::filesystem::path clip_model;  // TorchScript checkpoint (tools/fetch-clip.sh)
  std::filesystem::path clip_vocab;  // bpe_simple_vocab_16e6.txt.gz
  std::filesystem::path work_dir;    // where the FAISS index is kept; empty = not saved
  int thumbnail_side = 16;           // thumbnail embedder: side of the grey square
};

struct RetrievedItem {
  std::string id;
  std::size_t doc = 0;     // index into the corpus the retriever was made from
  double score = 0;        // higher is better: BM25 score, or cosine similarity (FAISS)
  double distance = -1;    // FAISS: squared L2 between unit vectors (= 2 - 2 cos); BM25: -1
  std::vector<int> pages;  // {0} for PageScope::cover, 0..page_count-1 for all; empty
                           // when the item's page count is unknown (ItemDocument)
};

class Retriever {
 public:
  virtual ~Retriever() = default;
  // Method and parameters, e.g. "bm25(field=meta,k1=1.5,b=0.75)".
  virtual std::string describe() const = 0;
  // The query this retriever forms for `target` (text, or the image file it embeds).
  virtual std::string query_for(const ItemDocument& target) const = 0;
  // At most k items, best first. BM25 may return the target itself (that is its job);
  // the FAISS retrievers never do and apply the category filter. Throws rar::DataError
  // when the target lacks what the query needs (e.g. no overview image).
  virtual std::vector<RetrievedItem> retrieve(const ItemDocument& target, std::size_t k) const = 0;
};

// The retrieval methods, one entry each: make_retriever, the CLI's choices and the run's
// pre-flight and fingerprint all read this list, so a retriever is added here and in its
// own file.
struct RetrieverSpec {
  std::string name;            // options.method: "bm25", "clip", "thumbnail"
  std::string summary;         // one line for --help
  bool examples = true;        // finds similar *other* items (FAISS; rag-images) vs a document
  bool needs_weights = false;  // loads a checkpoint (--clip-model)
  std::unique_ptr<Retriever> (*make)(const Corpus& corpus, const RetrievalOptions& options);
};
const std::vector<RetrieverSpec>& retriever_registry();
const RetrieverSpec* find_retriever(const std::string& name);
// The names of the registry, in order; only example retrievers when `examples_only`.
std::vector<std::string> retriever_names(bool examples_only = false);

// Loads librar_clip_torch.so (libtorch), which the retrievers with needs_weights run in,
// or throws rar::plugin::LoadError naming the paths tried and the command that builds it
// (tools/setup.sh --with-clip). Cheap after the first call; a run calls it in its
// pre-flight, before any page is rendered or any request is sent.
void require_clip_runtime();

// Builds the retriever named by options.method over a copy of `corpus`. For "clip" and
// "thumbnail" this embeds every cover image (or loads the saved index from
// options.work_dir when the embedder and every cover file are unchanged). Throws
// std::invalid_argument for an unknown method or a text-query template with a placeholder
// other than {{category}} and {{name}}, rar::DataError for unusable inputs, and
// std::runtime_error naming --clip-model and tools/fetch-clip.sh for a missing or
// unusable checkpoint.
std::unique_ptr<Retriever> make_retriever(const Corpus& corpus, const RetrievalOptions& options);

// The default text-query template file: clip_query.txt in rar::default_prompts_dir().
std::filesystem::path default_clip_query_template_path();

// Fills {{category}} and {{name}} in a text-query template through rar::render_template
// (template.hpp: Mustache, values verbatim) and drops the trailing newline of a template
// file. Throws std::invalid_argument naming `template_name` and the placeholder for any
// other placeholder; make_retriever checks the template this way before it embeds anything.
std::string fill_query_template(const std::string& tmpl, const ItemDocument& target,
                                const std::string& template_name = "text-query template");

// ---------------------------------------------------------------------------------------
// BM25 (exposed for tests and for anyone indexing other text)

// Lower-cases ASCII, folds the Latin-1/Latin Extended-A letters of product names
// ("APPLARÖ" -> "applaro"), and splits on every character that is not a letter or a
// digit; a run of letters and digits is one token ("applaro_2" -> "applaro", "2";
// "bekvam_3017" -> "bekvam", "3017"; "aa-2126479-2" -> "aa", "2126479", "2").
std::vector<std::string> bm25_tokenize(const std::string& text);

// Okapi BM25 over pre-tokenized documents:
//   score(q, d) = sum over query terms t (with repetition) of
//     idf(t) * tf(t,d) * (k1 + 1) / (tf(t,d) + k1 * (1 - b + b * |d| / avgdl))
//   idf(t) = ln(1 + (N - df(t) + 0.5) / (df(t) + 0.5))    (never negative)
class Bm25Index {
 public:
  Bm25Index(std::vector<std::vector<std::string>> docs, double k1 = 1.5, double b = 0.75);
  std::size_t size() const;
  double idf(const std::string& term) const;  // of a term absent from all docs: ln(1 + N+.5/.5)
  double score(const std::vector<std::string>& query, std::size_t doc) const;
  // Every document with its score, best first, ties by document index.
  std::vector<std::pair<std::size_t, double>> rank(const std::vector<std::string>& query) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

// ---------------------------------------------------------------------------------------
// CLIP text tokenizer: OpenAI CLIP's byte-level BPE (simple_tokenizer.py), in C++.

class ClipTokenizer {
 public:
  static constexpr int kStartOfText = 49406;
  static constexpr int kEndOfText = 49407;
  static constexpr int kContextLength = 77;

  // Reads the gzip'd merges file (bpe_simple_vocab_16e6.txt.gz). Throws std::runtime_error
  // naming the file when it is missing, not gzip, or has fewer merges than CLIP uses.
  static ClipTokenizer load(const std::filesystem::path& vocab_gz);

  // Token ids of the cleaned text, without start/end tokens.
  std::vector<int> encode(const std::string& text) const;
  // [start] + encode(text) + [end], cut to kContextLength (the end token kept last, like
  // clip.tokenize(truncate=True)) and zero-padded to kContextLength.
  std::vector<std::int64_t> tokenize(const std::string& text) const;
  // The text of a token id (byte-decoded, "</w>" shown as a trailing space).
  std::string decode(const std::vector<int>& ids) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

// Where the vocabulary is looked for when no flag gives it: $RAR_CLIP_VOCAB, else
// $RAR_CLIP_DIR/bpe_simple_vocab_16e6.txt.gz, else ./rar-clip/bpe_simple_vocab_16e6.txt.gz
// (where tools/fetch-clip.sh puts it). Returns the first candidate (even if absent).
std::filesystem::path default_clip_vocab_path();
// Likewise for the checkpoint: $RAR_CLIP_MODEL, else <clip dir>/ViT-B-32.pt.
std::filesystem::path default_clip_model_path();

// ---------------------------------------------------------------------------------------
// Embedders

class Embedder {
 public:
  virtual ~Embedder() = default;
  virtual std::string name() const = 0;  // "clip" | "thumbnail"
  // Identifies the weights and every parameter that shapes a vector (index cache key).
  virtual std::string fingerprint() const = 0;
  virtual int dim() const = 0;
  // One vector per image file, not normalized. Throws rar::DataError naming an
  // unreadable image.
  virtual std::vector<std::vector<float>> embed_images(
      const std::vector<std::filesystem::path>& images) const = 0;
  virtual bool supports_text() const = 0;
  // One vector per text; throws std::logic_error when !supports_text().
  virtual std::vector<std::vector<float>> embed_texts(
      const std::vector<std::string>& texts) const = 0;
};

// CLIP through libtorch. Throws std::runtime_error naming --clip-model and
// tools/fetch-clip.sh when the file is missing, is not TorchScript, or lacks
// encode_image / encode_text. The checkpoint's SHA-256 (its fingerprint) is kept in
// <work_dir>/file-hashes.json and not recomputed while the file's size, mtime
// and inode stay the same, and each distinct text's embedding is kept in
// <work_dir>/retrieval/clip-texts-<key>.json for that checkpoint; an empty work_dir
// hashes the checkpoint every time and keeps nothing.
std::unique_ptr<Embedder> make_clip_embedder(const std::filesystem::path& model,
                                             const std::filesystem::path& vocab,
                                             const std::filesystem::path& work_dir = {});
// Grey-level thumbnail: the image area-resized to side x side, mean-centred. Not CLIP.
std::unique_ptr<Embedder> make_thumbnail_embedder(int side = 16);

// CLIP's reference preprocessing (torchvision Resize(224, bicubic, antialias as PIL) on the
// shorter side, CenterCrop(224), ToTensor, Normalize(CLIP mean/std)) of an 8-bit RGB image,
// row-major, `width * height * 3` bytes. Returns 3 x 224 x 224 floats, channel-major.
std::vector<float> clip_preprocess(const std::uint8_t* rgb, int width, int height);
// The same for an image file (decoded with OpenCV; alpha dropped). Throws rar::DataError.
std::vector<float> clip_preprocess_file(const std::filesystem::path& image);

}  // namespace rar
