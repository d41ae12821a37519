// rar-eval retrieve: what a retrieval method would hand a prediction method for each item
// (items, pages, scores), as text or JSON.
#include <fmt/format.h>

#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/commands.hpp"
#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"

namespace rar::cli {
namespace {

struct RetrieveFlags {
  std::string items;
  std::string corpus_items = "all";
  std::string method = "bm25";
  int k = -1;  // method default: 1 for bm25, 3 for the image retrievers (the paper's)
  std::string pages = "all";
  std::string field = "meta";
  double k1 = 1.5, b = 0.75;
  std::string rag_query = "text";
  std::string filter = "within";
  std::filesystem::path clip_model, clip_vocab, query_template;
  int thumbnail_side = 16;
  int dpi = 100;
  unsigned jobs = 0;
  bool json = false;
};

RetrievalOptions retrieval_options(const RetrieveFlags& f, const GlobalOptions& g) {
  RetrievalOptions o;
  o.method = f.method;
  o.pages = parse_page_scope(f.pages);
  o.field = parse_bm25_field(f.field);
  o.k1 = f.k1;
  o.b = f.b;
  o.query = parse_rag_query(f.rag_query);
  o.filter = parse_category_filter(f.filter);
  o.clip_model = f.clip_model.empty() ? default_clip_model_path() : f.clip_model;
  o.clip_vocab = f.clip_vocab.empty() ? default_clip_vocab_path() : f.clip_vocab;
  if (!f.query_template.empty()) o.query_template = read_file(f.query_template);
  o.work_dir = g.work;
  o.thumbnail_side = f.thumbnail_side;
  return o;
}

bool pages_known(const Corpus& corpus, const RetrievedItem& hit) {
  return corpus.at(hit.doc).page_count != ItemDocument::kUnknownPageCount;
}

// "pages" is null when the item's page count is unknown (its pages never prepared).
nlohmann::json to_json(const std::string& id, const std::string& method, const std::string& query,
                       const std::vector<RetrievedItem>& hits, const Corpus& corpus) {
  nlohmann::json out = {{"item", id}, {"method", method}, {"query", query}};
  out["retrieved"] = nlohmann::json::array();
  for (std::size_t r = 0; r < hits.size(); ++r) {
    nlohmann::json h = {
        {"rank", r + 1},
        {"item", hits[r].id},
        {"score", hits[r].score},
        {"pages", pages_known(corpus, hits[r]) ? nlohmann::json(hits[r].pages) : nlohmann::json()}};
    if (hits[r].distance >= 0) h["distance"] = hits[r].distance;
    out["retrieved"].push_back(std::move(h));
  }
  return out;
}

void print_text(const std::string& id, const std::string& method, const std::string& query,
                const std::vector<RetrievedItem>& hits, const Corpus& corpus) {
  std::cout << fmt::format("{}  {}  query \"{}\"\n", id, method, query);
  if (hits.empty()) std::cout << "  (nothing retrieved)\n";
  for (std::size_t r = 0; r < hits.size(); ++r) {
    const auto& h = hits[r];
    std::string pages = h.pages.empty() ? "none" : std::to_string(h.pages.front());
    if (h.pages.size() > 1) pages += "-" + std::to_string(h.pages.back());
    pages = pages_known(corpus, h) ? fmt::format("{} ({})", pages, h.pages.size())
                                   : "unknown (not prepared)";
    std::cout << fmt::format("  {}. {:<24} score {:.6f}{}  pages {}\n", r + 1, h.id, h.score,
                             h.distance >= 0 ? fmt::format("  L2^2 {:.6f}", h.distance) : "",
                             pages);
  }
}

// Returns the number of targets that failed.
int run_retrieve(const RetrieveFlags& f, const GlobalOptions& g) {
  RetrievalOptions options;
  try {
    options = retrieval_options(f, g);
  } catch (const std::invalid_argument& e) {
    throw CLI::ValidationError(e.what());
  }
  const Dataset ds = Dataset::load(data_dir(g));
  const std::vector<const Item*> targets = ds.select(f.items);
  const std::vector<const Item*> corpus_items = ds.select(f.corpus_items);
  const Corpus corpus =
      prepared_corpus(corpus_items, g.work, f.method != "bm25" || f.field != "meta", f.dpi, f.jobs);
  std::unique_ptr<Retriever> retriever;
  try {
    retriever = make_retriever(corpus, options);
  } catch (const std::invalid_argument& e) {  // a flag combination that cannot work
    throw CLI::ValidationError(e.what());
  }
  const std::size_t k = f.k >= 0 ? static_cast<std::size_t>(f.k) : f.method == "bm25" ? 1 : 3;

  nlohmann::json results = nlohmann::json::array();
  int failed = 0;
  for (const Item* item : targets) {
    ItemDocument target = item_document(*item);
    try {
      if (options.query == RagQuery::overview && f.method != "bm25") {
        const PartsOverview ov = render_parts_overview(*item, g.work);
        for (const std::string& w : ov.warnings)  // cached: warned about when drawn
          rar::log::at(ov.cached ? rar::log::Level::kDebug : rar::log::Level::kWarn, "{}", w);
        target.overview_image = ov.image;
      }
      const auto hits = retriever->retrieve(target, k);
      const std::string query = retriever->query_for(target);
      if (f.json)
        results.push_back(to_json(target.id, retriever->describe(), query, hits, corpus));
      else
        print_text(target.id, retriever->describe(), query, hits, corpus);
    } catch (const DataError& e) {  // this item only; the others still run
      ++failed;
      rar::log::error("{}", e.what());
      if (f.json) results.push_back({{"item", target.id}, {"error", e.what()}});
    }
  }
  if (f.json) std::cout << nlohmann::json{{"version", 1}, {"results", results}}.dump(2) << "\n";
  return failed;
}

}  // namespace

void add_retrieve_command(CLI::App& app, GlobalOptions& g) {
  auto f = std::make_shared<RetrieveFlags>();
  CLI::App* cmd = app.add_subcommand(
      "retrieve", "Show what a retrieval method retrieves for items (items, pages, scores)");
  cmd->add_option("--items", f->items, "Target items, comma-separated Category/name, or all")
      ->required();
  cmd->add_option("--corpus", f->corpus_items,
                  "Items the corpus holds (comma-separated, default all)")
      ->capture_default_str();
  cmd->add_option("--method", f->method,
                  [] {
                    std::string help = "Retriever:";
                    for (const RetrieverSpec& r : retriever_registry())
                      help += " " + r.name + " (" + r.summary + ")";
                    return help;
                  }())
      ->check(CLI::IsMember(retriever_names()))
      ->capture_default_str();
  cmd->add_option("-k,--k", f->k, "Items to retrieve (default 1 for bm25, 3 otherwise)");
  cmd->add_option("--pages", f->pages, "Pages handed on per retrieved item: cover | all")
      ->check(CLI::IsMember({"cover", "all"}))
      ->capture_default_str();
  cmd->add_option("--field", f->field, "BM25 field: meta (\"Category name\") | text | both")
      ->check(CLI::IsMember({"meta", "text", "both"}))
      ->capture_default_str();
  cmd->add_option("--k1", f->k1, "BM25 k1")->capture_default_str();
  cmd->add_option("--b", f->b, "BM25 b")->capture_default_str();
  cmd->add_option("--rag-query", f->rag_query,
                  "Image retrieval query: text (prompts/clip_query.txt) | overview (the "
                  "target's parts overview)")
      ->check(CLI::IsMember({"text", "overview"}))
      ->capture_default_str();
  cmd->add_option("--filter", f->filter, "within (same category) | cross")
      ->check(CLI::IsMember({"within", "cross"}))
      ->capture_default_str();
  cmd->add_option("--clip-model", f->clip_model,
                  "CLIP ViT-B/32 TorchScript checkpoint (default $RAR_CLIP_MODEL, else "
                  "./rar-clip/ViT-B-32.pt from tools/fetch-clip.sh)")
      ->type_name("FILE");
  cmd->add_option("--clip-vocab", f->clip_vocab,
                  "CLIP BPE merges (default $RAR_CLIP_VOCAB, else ./rar-clip/)")
      ->type_name("FILE");
  cmd->add_option("--query-template", f->query_template,
                  "Text-query template with {{category}} and {{name}} (default "
                  "prompts/clip_query.txt)")
      ->type_name("FILE");
  cmd->add_option("--thumbnail-side", f->thumbnail_side, "Thumbnail embedder: side in pixels")
      ->capture_default_str();
  cmd->add_option("--dpi", f->dpi, "Page rendering DPI (assets stage)")->capture_default_str();
  cmd->add_option("-j,--jobs", f->jobs, "Rendering threads (0 = all cores)");
  cmd->add_flag("--json", f->json, "JSON instead of text");
  cmd->callback([f, &g] {
    if (const int failed = run_retrieve(*f, g))
      throw DataError(fmt::format("retrieve: {} item(s) failed (see above)", failed));
  });
}

}  // namespace rar::cli
