// The one template engine for prompts: every file in prompts/ is a Mustache template
// (kainjow/mustache, Debian's libkainjow-mustache-dev), filled here and nowhere else.
//
// Placeholders are `{{name}}`. Prompts are plain text, not HTML: values are inserted
// verbatim (`"`, `<`, `&` stay as they are; `{{name}}` and `{{{name}}}` give the same text),
// so a JSON value such as the oracle's connections reaches the model unchanged.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>

namespace rar {

// Fills `text`, the template called `name`, with `values`. Throws std::invalid_argument
// naming the template and the placeholder when a name the template uses has no value
// ("<name>: no value for {{key}}"; Mustache itself would render it empty), and naming the
// template for malformed Mustache (an unclosed tag, an unmatched section) or a partial
// (`{{> x}}`: prompts do not include one another).
std::string render_template(const std::string& name, const std::string& text,
                            const std::map<std::string, std::string>& values);

// The HTML variant, for the pages of `rar-eval view` (templates/view/): every `{{name}}` is
// HTML-escaped (& < > " ' become entities) exactly once; `{{{name}}}` inserts a value
// verbatim and is only for HTML that another render_html_template call produced.
// `values` is JSON: objects give names, arrays repeat a section, a bool or an empty array
// hides one; strings are inserted as they are, numbers as their JSON text, null as empty.
// `partials` are the templates `{{> name}}` may include (page head, the inlined CSS/JS,
// the SVG graph). As render_template, a name the template uses that no value or
// enclosing section provides is an error naming the template and the name, and so is an
// unknown partial or malformed Mustache.
std::string render_html_template(const std::string& name, const std::string& text,
                                 const nlohmann::json& values,
                                 const std::map<std::string, std::string>& partials = {});

}  // namespace rar
