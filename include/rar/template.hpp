// The one template engine for prompts: every file in prompts/ is a Mustache template
// (kainjow/mustache, Debian's libkainjow-mustache-dev), filled here and nowhere else.
//
// Placeholders are `{{name}}`. Prompts are plain text, not HTML: values are inserted
// verbatim (`"`, `<`, `&` stay as they are; `{{name}}` and `{{{name}}}` give the same text),
// so a JSON value such as the oracle's connections reaches the model unchanged.
#pragma once

#include <map>
#include <string>

namespace rar {

// Fills `text`, the template called `name`, with `values`. Throws std::invalid_argument
// naming the template and the placeholder when a name the template uses has no value
// ("<name>: no value for {{key}}"; Mustache itself would render it empty), and naming the
// template for malformed Mustache (an unclosed tag, an unmatched section) or a partial
// (`{{> x}}`: prompts do not include one another).
std::string render_template(const std::string& name, const std::string& text,
                            const std::map<std::string, std::string>& values);

}  // namespace rar
