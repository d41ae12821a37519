// Mustache through kainjow/mustache: for prompts with HTML escaping off, for the viewer's
// pages with it on; in both, missing values are errors.
#include "rar/template.hpp"

#include <kainjow/mustache.hpp>
#include <stdexcept>

namespace rar {
namespace {

namespace mstch = kainjow::mustache;

// Mustache's own lookup, remembering the first name that found no value: kainjow renders
// such a name as empty text, which for a prompt is a silent hole.
class RecordingContext : public mstch::context<std::string> {
 public:
  explicit RecordingContext(const mstch::data* root) : mstch::context<std::string>(root) {}

  const mstch::data* get(const std::string& name) const override {
    const mstch::data* v = mstch::context<std::string>::get(name);
    if (!v && missing.empty()) missing = name;
    return v;
  }
  const mstch::data* get_partial(const std::string& name) const override {
    if (partial.empty()) partial = name;
    return nullptr;
  }

  mutable std::string missing, partial;
};

// JSON as Mustache data: objects and arrays as they are, strings verbatim (the renderer
// escapes them), numbers as their JSON text, null as the empty string.
mstch::data to_data(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::object: {
      mstch::data obj{mstch::data::type::object};
      for (auto it = j.begin(); it != j.end(); ++it) obj.set(it.key(), to_data(it.value()));
      return obj;
    }
    case nlohmann::json::value_t::array: {
      mstch::data list{mstch::data::type::list};
      for (const auto& v : j) list.push_back(to_data(v));
      return list;
    }
    case nlohmann::json::value_t::string:
      return mstch::data(j.get_ref<const std::string&>());
    case nlohmann::json::value_t::boolean:
      return mstch::data(j.get<bool>());
    case nlohmann::json::value_t::null:
      return mstch::data(std::string());
    default:
      return mstch::data(j.dump());
  }
}

// The recording lookup of values, with the partials of one render.
class HtmlContext : public RecordingContext {
 public:
  HtmlContext(const mstch::data* root, const std::map<std::string, std::string>& partials)
      : RecordingContext(root) {
    for (const auto& [name, text] : partials) {
      const std::string* t = &text;
      partials_.emplace(name, mstch::data(mstch::partial([t] { return *t; })));
    }
  }
  const mstch::data* get_partial(const std::string& name) const override {
    auto it = partials_.find(name);
    if (it != partials_.end()) return &it->second;
    if (partial.empty()) partial = name;
    return nullptr;
  }

 private:
  std::map<std::string, mstch::data> partials_;
};

}  // namespace

std::string render_template(const std::string& name, const std::string& text,
                            const std::map<std::string, std::string>& values) {
  mstch::mustache tmpl(text);
  if (!tmpl.is_valid())
    throw std::invalid_argument(name + ": not a valid template: " + tmpl.error_message());
  tmpl.set_custom_escape([](const std::string& s) { return s; });
  mstch::data root;  // an object
  for (const auto& [key, value] : values) root.set(key, value);
  RecordingContext ctx(&root);
  std::string out = tmpl.render(ctx);
  if (!tmpl.is_valid())
    throw std::invalid_argument(name + ": cannot be filled: " + tmpl.error_message());
  if (!ctx.partial.empty())
    throw std::invalid_argument(name + ": partials are not supported ({{> " + ctx.partial + "}})");
  if (!ctx.missing.empty())
    throw std::invalid_argument(name + ": no value for {{" + ctx.missing + "}}");
  return out;
}

std::string render_html_template(const std::string& name, const std::string& text,
                                 const nlohmann::json& values,
                                 const std::map<std::string, std::string>& partials) {
  mstch::mustache tmpl(text);
  if (!tmpl.is_valid())
    throw std::invalid_argument(name + ": not a valid template: " + tmpl.error_message());
  // kainjow's default escape is HTML's (& < > " ' as entities); it is left in place.
  const mstch::data root = to_data(values.is_null() ? nlohmann::json::object() : values);
  HtmlContext ctx(&root, partials);
  std::string out = tmpl.render(ctx);
  if (!tmpl.is_valid())
    throw std::invalid_argument(name + ": cannot be filled: " + tmpl.error_message());
  if (!ctx.partial.empty())
    throw std::invalid_argument(name + ": no partial {{> " + ctx.partial + "}}");
  if (!ctx.missing.empty())
    throw std::invalid_argument(name + ": no value for {{" + ctx.missing + "}}");
  return out;
}

}  // namespace rar
