#include "rar/methods.hpp"

#include <algorithm>
#include <stdexcept>

#include "rar/template.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// The templates every request renders, whatever the method.
const char* kSharedTemplates[] = {"system", "baseline", "answer"};

// The templates of the five methods from before the registry, in the order the run
// fingerprint hashed them then (PromptSet::legacy_digest), so that results files written
// before fingerprints were per config still resume.
const char* kClipQueryTemplate = "clip_query";
const char* kDigestOrder[] = {"system",    "baseline",    "cover_page", "full_manual",
                              "rag_intro", "rag_example", "oracle",     "answer"};

void add_pages(Retrieved& r, const std::vector<fs::path>& pages) {
  for (const fs::path& p : pages) r.content.push_back({"", p});
}

std::vector<fs::path> pages_or_throw(MaterialSource& m, const Item& source, const Item& target) {
  std::vector<fs::path> pages = m.manual_pages(source);
  if (pages.empty())
    throw MissingMaterial(target.id() + ": the manual of " + source.id() +
                          " has no readable pages");
  return pages;
}

RetrievalHit manual_or_throw(MaterialSource& m, const Item& target) {
  RetrievalHit found = m.find_manual(target);
  if (!found.item) throw MissingMaterial(target.id() + ": document retrieval found no manual");
  return found;
}

// cover-page and full-manual: the manual document retrieval finds, its first `max_pages`
// pages (all when 0), introduced by `template_name`.
Retrieved manual_pages_of_found(const PromptSet& prompts, MaterialSource& materials,
                                const Item& target, const std::string& template_name,
                                std::size_t max_pages) {
  Retrieved r;
  const RetrievalHit hit = manual_or_throw(materials, target);
  const Item& manual = *hit.item;
  std::vector<fs::path> pages = pages_or_throw(materials, manual, target);
  if (max_pages > 0 && pages.size() > max_pages) pages.resize(max_pages);
  std::map<std::string, std::string> vars = {{"manual_category", manual.category},
                                             {"manual_name", manual.name},
                                             {"pages", std::to_string(pages.size())}};
  r.content.push_back({prompts.render(template_name, vars), {}});
  add_pages(r, pages);
  r.items.push_back(manual.id());
  r.hits.push_back(hit);
  return r;
}

Retrieved retrieve_nothing(const PromptSet&, MaterialSource&, const MethodConfig&, const Item&) {
  return {};
}

Retrieved retrieve_cover_page(const PromptSet& prompts, MaterialSource& materials,
                              const MethodConfig&, const Item& target) {
  return manual_pages_of_found(prompts, materials, target, "cover_page", 1);
}

Retrieved retrieve_full_manual(const PromptSet& prompts, MaterialSource& materials,
                               const MethodConfig&, const Item& target) {
  return manual_pages_of_found(prompts, materials, target, "full_manual", 0);
}

Retrieved retrieve_similar_manuals(const PromptSet& prompts, MaterialSource& materials,
                                   const MethodConfig& config, const Item& target) {
  if (config.k < 1) throw std::invalid_argument(config.method + " needs k >= 1");
  std::vector<RetrievalHit> hits = materials.similar_items(target, config.k, config.scope);
  std::vector<const Item*> similar;
  for (const RetrievalHit& h : hits)
    if (h.item) similar.push_back(h.item);
  if (similar.empty())
    throw MissingMaterial(target.id() + ": example retrieval (" + to_string(config.scope) +
                          ") found no similar item");
  Retrieved r;
  std::string k = std::to_string(similar.size());
  r.content.push_back({prompts.render("rag_intro", {{"k", k}}), {}});
  for (std::size_t i = 0; i < similar.size(); ++i) {
    std::vector<fs::path> pages = pages_or_throw(materials, *similar[i], target);
    r.content.push_back({prompts.render("rag_example", {{"rank", std::to_string(i + 1)},
                                                        {"k", k},
                                                        {"category", similar[i]->category},
                                                        {"name", similar[i]->name},
                                                        {"pages", std::to_string(pages.size())}}),
                         {}});
    add_pages(r, pages);
    r.items.push_back(similar[i]->id());
  }
  for (const RetrievalHit& h : hits)
    if (h.item) r.hits.push_back(h);
  return r;
}

// similar-overviews: the parts overviews of the k items most similar to the target and no
// manual page, an ablation of rag-images: does the model need the manuals, or only a
// similar object?
Retrieved retrieve_similar_overviews(const PromptSet& prompts, MaterialSource& materials,
                                     const MethodConfig& config, const Item& target) {
  if (config.k < 1) throw std::invalid_argument(config.method + " needs k >= 1");
  std::vector<RetrievalHit> hits = materials.similar_items(target, config.k, config.scope);
  hits.erase(
      std::remove_if(hits.begin(), hits.end(), [](const RetrievalHit& h) { return !h.item; }),
      hits.end());
  if (hits.empty())
    throw MissingMaterial(target.id() + ": example retrieval (" + to_string(config.scope) +
                          ") found no similar item");
  Retrieved r;
  const std::string k = std::to_string(hits.size());
  r.content.push_back({prompts.render("similar_overviews_intro", {{"k", k}}), {}});
  for (std::size_t i = 0; i < hits.size(); ++i) {
    const Item& similar = *hits[i].item;
    fs::path overview = materials.overview_image(similar);
    if (overview.empty())
      throw MissingMaterial(target.id() + ": no parts overview image of " + similar.id());
    r.content.push_back(
        {prompts.render("similar_overview", {{"rank", std::to_string(i + 1)},
                                             {"k", k},
                                             {"category", similar.category},
                                             {"name", similar.name},
                                             {"parts_ct", std::to_string(similar.parts_ct)}}),
         {}});
    r.content.push_back({"", overview});
    r.items.push_back(similar.id());
    r.hits.push_back(hits[i]);
  }
  return r;
}

Retrieved retrieve_ground_truth(const PromptSet& prompts, MaterialSource&, const MethodConfig&,
                                const Item& target) {
  json conns = json::array();
  for (const Edge& e : target.connections)
    conns.push_back({{"part1", e.first}, {"part2", e.second}});
  Retrieved r;
  r.content.push_back(
      {prompts.render("oracle", {{"connections", json{{"connections", conns}}.dump()}}), {}});
  return r;
}

}  // namespace

std::string to_string(RetrievalScope s) {
  return s == RetrievalScope::kWithin ? "within" : "cross";
}

RetrievalScope parse_retrieval_scope(const std::string& s) {
  if (s == "within") return RetrievalScope::kWithin;
  if (s == "cross") return RetrievalScope::kCross;
  throw std::invalid_argument("retrieval scope must be 'within' or 'cross', not '" + s + "'");
}

const std::vector<MethodSpec>& method_registry() {
  static const std::vector<MethodSpec> registry = {
      {.name = "zero-shot", .summary = "nothing", .retrieve = retrieve_nothing},
      {.name = "cover-page",
       .summary = "the cover page of the manual that document retrieval (BM25) finds",
       .uses_document_retrieval = true,
       .prompt_files = {"cover_page"},
       .retrieve = retrieve_cover_page},
      {.name = "rag-images",
       .summary = "the full manuals of the k items most similar to the target (--k, --retrieval)",
       .takes_k = true,
       .takes_scope = true,
       .uses_example_retrieval = true,
       .prompt_files = {"rag_intro", "rag_example"},
       .retrieve = retrieve_similar_manuals},
      {.name = "full-manual",
       .summary = "every page of the manual that document retrieval finds",
       .uses_document_retrieval = true,
       .prompt_files = {"full_manual"},
       .retrieve = retrieve_full_manual},
      {.name = "similar-overviews",
       .summary = "the parts overviews of the k items most similar to the target, no manual "
                  "page (--k, --retrieval): whether the manual or only a similar object helps",
       .takes_k = true,
       .takes_scope = true,
       .uses_example_retrieval = true,
       .prompt_files = {"similar_overviews_intro", "similar_overview"},
       .retrieve = retrieve_similar_overviews},
      {.name = "oracle",
       .summary = "the ground-truth connections, as a document (the upper bound)",
       .prompt_files = {"oracle"},
       .retrieve = retrieve_ground_truth},
  };
  return registry;
}

const MethodSpec* find_method(const std::string& name) {
  for (const MethodSpec& m : method_registry())
    if (m.name == name) return &m;
  return nullptr;
}

const std::vector<std::string>& method_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const MethodSpec& m : method_registry()) n.push_back(m.name);
    return n;
  }();
  return names;
}

bool is_method(const std::string& name) { return find_method(name) != nullptr; }

std::string MethodConfig::id() const {
  const MethodSpec* spec = find_method(method);
  const TaskSpec* t = find_task(task);
  std::string id = (t ? t->id_prefix : task + "/") + method;
  if (spec && spec->takes_k) id += "/k=" + std::to_string(k);
  if (spec && spec->takes_scope) id += "/" + to_string(scope);
  return id;
}

fs::path PromptSet::default_dir() { return default_prompts_dir(); }

PromptSet PromptSet::load(const fs::path& dir) {
  PromptSet set;
  auto read = [&](const std::string& file) {
    fs::path p = dir / file;
    try {
      return set.files_[file] = read_file(p);
    } catch (const std::exception& e) {
      throw DataError("prompt template " + p.string() +
                      " cannot be read (set --prompts or $RAR_PROMPTS_DIR to the prompts/ "
                      "directory): " +
                      e.what());
    }
  };
  std::vector<std::string> names(std::begin(kDigestOrder), std::end(kDigestOrder));
  auto want = [&](const std::string& name) {
    if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  };
  for (const char* name : kSharedTemplates) want(name);
  for (const MethodSpec& m : method_registry())
    for (const std::string& name : m.prompt_files) want(name);
  for (const TaskSpec& t : task_registry()) {
    want(t.system_template);
    want(t.answer_template);
    for (const TaskMethodOverride& o : t.overrides)
      for (const std::string& name : o.prompt_files) want(name);
  }
  want(kClipQueryTemplate);
  for (const std::string& name : names) {
    std::string text = read(name + ".txt");
    while (!text.empty() && text.back() == '\n') text.pop_back();
    set.templates_[name] = text;
  }
  for (const TaskSpec& t : task_registry()) {
    json format = json::parse(read(t.response_format), nullptr, false);
    if (format.is_discarded() || !format.is_object())
      throw DataError("prompt file " + (dir / t.response_format).string() +
                      " is not a JSON object");
    set.task_formats_[t.name] = std::move(format);
  }
  set.response_format_ = set.task_formats_.at(kConnectionsTask);
  return set;
}

const std::string& PromptSet::text(const std::string& template_name) const {
  auto it = templates_.find(template_name);
  if (it == templates_.end())
    throw std::invalid_argument("no prompt template '" + template_name + "'");
  return it->second;
}

const json& PromptSet::response_format(const std::string& task) const {
  auto it = task_formats_.find(task);
  if (it == task_formats_.end()) throw std::invalid_argument("no task '" + task + "'");
  return it->second;
}

std::string PromptSet::digest_of(const std::vector<std::string>& template_names) const {
  return digest_of(template_names, "response_format.json");
}

std::string PromptSet::digest_of(const std::vector<std::string>& template_names,
                                 const std::string& response_format_file) const {
  std::string all;
  auto add = [&](const std::string& file) {
    auto it = files_.find(file);
    if (it == files_.end()) throw std::invalid_argument("no prompt file '" + file + "'");
    all += file + "\n" + it->second + "\n";
  };
  for (const std::string& name : template_names) add(name + ".txt");
  add(response_format_file);
  return sha256_hex(all);
}

std::vector<std::string> PromptSet::templates_of(const MethodSpec& method) {
  std::vector<std::string> names(std::begin(kSharedTemplates), std::end(kSharedTemplates));
  names.insert(names.end(), method.prompt_files.begin(), method.prompt_files.end());
  return names;
}

std::string PromptSet::legacy_digest() const {
  return digest_of({std::begin(kDigestOrder), std::end(kDigestOrder)});
}

std::string PromptSet::render(const std::string& template_name,
                              const std::map<std::string, std::string>& values) const {
  auto it = templates_.find(template_name);
  if (it == templates_.end())
    throw std::invalid_argument("no prompt template '" + template_name + "'");
  return render_template("prompt template " + template_name + ".txt", it->second, values);
}

RequestBuilder::RequestBuilder(const PromptSet& prompts, MaterialSource& materials)
    : prompts_(prompts), materials_(materials) {}

BuiltRequest RequestBuilder::build(const MethodConfig& config, const Item& target) const {
  const MethodSpec* spec = find_method(config.method);
  if (!spec) throw std::invalid_argument("unknown method '" + config.method + "'");
  const TaskSpec* task = find_task(config.task);
  if (!task) throw std::invalid_argument("unknown task '" + config.task + "'");
  const TaskMethodOverride* override = task->override_of(config.method);
  const std::map<std::string, std::string> item_vars = {
      {"category", target.category},
      {"name", target.name},
      {"parts_ct", std::to_string(target.parts_ct)},
      {"last_part", std::to_string(std::max(0, target.parts_ct - 1))}};

  // The retrieval hook: the only thing in which the methods differ.
  Retrieved r =
      (override ? override->retrieve : spec->retrieve)(prompts_, materials_, config, target);

  fs::path overview = materials_.overview_image(target);
  if (overview.empty()) throw MissingMaterial(target.id() + ": no parts overview image");

  BuiltRequest built;
  Message system{"system", {{prompts_.render(task->system_template, item_vars), {}}}};
  Message user{"user", {{prompts_.render("baseline", item_vars), {}}, {"", overview}}};
  for (ContentPart& part : r.content) user.content.push_back(std::move(part));
  user.content.push_back({prompts_.render(task->answer_template, item_vars), {}});
  built.request.messages = {std::move(system), std::move(user)};
  built.request.response_format = prompts_.response_format(task->name);
  built.retrieved = std::move(r.items);
  built.hits = std::move(r.hits);
  built.images = built.request.image_count();
  return built;
}

}  // namespace rar
