#include "rar/methods.hpp"

#include <algorithm>
#include <stdexcept>

#include "rar/template.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

const char* kTemplates[] = {"system",    "baseline",    "cover_page", "full_manual",
                            "rag_intro", "rag_example", "oracle",     "answer"};

// What a method's retrieval hook adds to the user message: text and images in order.
struct Retrieved {
  std::vector<ContentPart> content;
  std::vector<std::string> items;
};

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

const Item& manual_or_throw(MaterialSource& m, const Item& target) {
  const Item* found = m.find_manual(target);
  if (!found) throw MissingMaterial(target.id() + ": document retrieval found no manual");
  return *found;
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

const std::vector<std::string>& method_names() {
  static const std::vector<std::string> names = {"zero-shot", "cover-page", "rag-images",
                                                 "full-manual", "oracle"};
  return names;
}

bool is_method(const std::string& name) {
  const auto& n = method_names();
  return std::find(n.begin(), n.end(), name) != n.end();
}

std::string MethodConfig::id() const {
  if (method != "rag-images") return method;
  return method + "/k=" + std::to_string(k) + "/" + to_string(scope);
}

fs::path PromptSet::default_dir() { return default_prompts_dir(); }

PromptSet PromptSet::load(const fs::path& dir) {
  PromptSet set;
  std::string all;
  auto read = [&](const std::string& file) {
    fs::path p = dir / file;
    try {
      std::string text = read_file(p);
      all += file + "\n" + text + "\n";
      return text;
    } catch (const std::exception& e) {
      throw DataError("prompt template " + p.string() +
                      " cannot be read (set --prompts or $RAR_PROMPTS_DIR to the prompts/ "
                      "directory): " +
                      e.what());
    }
  };
  for (const char* name : kTemplates) {
    std::string text = read(std::string(name) + ".txt");
    while (!text.empty() && text.back() == '\n') text.pop_back();
    set.templates_[name] = text;
  }
  std::string rf = read("response_format.json");
  set.response_format_ = json::parse(rf, nullptr, false);
  if (set.response_format_.is_discarded())
    throw DataError("prompt file " + (dir / "response_format.json").string() +
                    " is not valid JSON");
  set.digest_ = sha256_hex(all);
  return set;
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
  if (!is_method(config.method))
    throw std::invalid_argument("unknown method '" + config.method + "'");
  const std::map<std::string, std::string> item_vars = {
      {"category", target.category},
      {"name", target.name},
      {"parts_ct", std::to_string(target.parts_ct)},
      {"last_part", std::to_string(std::max(0, target.parts_ct - 1))}};

  // The retrieval hook: the only thing in which the methods differ.
  Retrieved r;
  const std::string& m = config.method;
  if (m == "cover-page" || m == "full-manual") {
    const Item& manual = manual_or_throw(materials_, target);
    std::vector<fs::path> pages = pages_or_throw(materials_, manual, target);
    if (m == "cover-page") pages.resize(1);
    std::map<std::string, std::string> vars = {{"manual_category", manual.category},
                                               {"manual_name", manual.name},
                                               {"pages", std::to_string(pages.size())}};
    r.content.push_back(
        {prompts_.render(m == "cover-page" ? "cover_page" : "full_manual", vars), {}});
    add_pages(r, pages);
    r.items.push_back(manual.id());
  } else if (m == "rag-images") {
    if (config.k < 1) throw std::invalid_argument("rag-images needs k >= 1");
    std::vector<const Item*> similar = materials_.similar_items(target, config.k, config.scope);
    if (similar.empty())
      throw MissingMaterial(target.id() + ": example retrieval (" + to_string(config.scope) +
                            ") found no similar item");
    std::string k = std::to_string(similar.size());
    r.content.push_back({prompts_.render("rag_intro", {{"k", k}}), {}});
    for (std::size_t i = 0; i < similar.size(); ++i) {
      std::vector<fs::path> pages = pages_or_throw(materials_, *similar[i], target);
      r.content.push_back(
          {prompts_.render("rag_example", {{"rank", std::to_string(i + 1)},
                                           {"k", k},
                                           {"category", similar[i]->category},
                                           {"name", similar[i]->name},
                                           {"pages", std::to_string(pages.size())}}),
           {}});
      add_pages(r, pages);
      r.items.push_back(similar[i]->id());
    }
  } else if (m == "oracle") {
    json conns = json::array();
    for (const Edge& e : target.connections)
      conns.push_back({{"part1", e.first}, {"part2", e.second}});
    r.content.push_back(
        {prompts_.render("oracle", {{"connections", json{{"connections", conns}}.dump()}}), {}});
  }

  fs::path overview = materials_.overview_image(target);
  if (overview.empty()) throw MissingMaterial(target.id() + ": no parts overview image");

  BuiltRequest built;
  Message system{"system", {{prompts_.render("system", item_vars), {}}}};
  Message user{"user", {{prompts_.render("baseline", item_vars), {}}, {"", overview}}};
  for (ContentPart& part : r.content) user.content.push_back(std::move(part));
  user.content.push_back({prompts_.render("answer", item_vars), {}});
  built.request.messages = {std::move(system), std::move(user)};
  built.request.response_format = prompts_.response_format();
  built.retrieved = std::move(r.items);
  built.images = built.request.image_count();
  return built;
}

}  // namespace rar
