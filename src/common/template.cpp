// Mustache through kainjow/mustache, with HTML escaping off and missing values as errors.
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

}  // namespace rar
