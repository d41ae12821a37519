// render_template: the one Mustache engine for prompts/ (plain text, missing values are
// errors), and the one placeholder syntax across every prompt file.
#include "rar/template.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <regex>
#include <stdexcept>

#include "rar/util.hpp"

namespace {

using rar::render_template;

std::string error_of(const std::string& name, const std::string& text,
                     const std::map<std::string, std::string>& values) {
  try {
    render_template(name, text, values);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Template, FillsEveryPlaceholderAndKeepsTheRest) {
  EXPECT_EQ(render_template("t", "A {{category}} called {{name}}, {{category}} again.\n",
                            {{"category", "Chair"}, {"name", "applaro"}}),
            "A Chair called applaro, Chair again.\n");
  EXPECT_EQ(render_template("t", "no placeholders\n\nat all", {}), "no placeholders\n\nat all");
  EXPECT_EQ(render_template("t", "{{ name }}", {{"name", "x"}}), "x");
  // Values that are not used are fine.
  EXPECT_EQ(render_template("t", "{{a}}", {{"a", "1"}, {"b", "2"}}), "1");
  // Single braces are text: the answer prompt spells out JSON.
  EXPECT_EQ(render_template("t", R"(Answer {"connections": [{"part1": i}]} for {{n}} parts)",
                            {{"n", "3"}}),
            R"(Answer {"connections": [{"part1": i}]} for 3 parts)");
}

TEST(Template, ValuesAreVerbatimNotHtmlEscaped) {
  const std::string json =
      R"({"connections": [{"part1": 0, "part2": 1}], "note": "a<b & c>d 'q'"})";
  EXPECT_EQ(render_template("oracle.txt", "Connections:\n{{connections}}", {{"connections", json}}),
            "Connections:\n" + json);
  EXPECT_EQ(render_template("t", "{{{v}}}|{{&v}}|{{v}}", {{"v", "\"<&>\""}}),
            "\"<&>\"|\"<&>\"|\"<&>\"");
  // A value is not itself a template.
  EXPECT_EQ(render_template("t", "{{v}}", {{"v", "{{other}}"}}), "{{other}}");
}

TEST(Template, MissingValueNamesTemplateAndPlaceholder) {
  EXPECT_EQ(error_of("prompt template baseline.txt", "- Category: {{category}}\n- Name: {{name}}",
                     {{"category", "Chair"}}),
            "prompt template baseline.txt: no value for {{name}}");
  EXPECT_EQ(error_of("q", "{{ spaced }}", {}), "q: no value for {{spaced}}");
  EXPECT_EQ(error_of("q", "{{{raw}}}", {}), "q: no value for {{raw}}");
  EXPECT_EQ(error_of("q", "{{#section}}x{{/section}}", {}), "q: no value for {{section}}");
}

TEST(Template, MalformedTemplatesAndPartialsAreErrorsNamingTheTemplate) {
  EXPECT_EQ(error_of("bad.txt", "open {{name", {{"name", "x"}}).rfind("bad.txt: not a valid", 0),
            0u);
  EXPECT_EQ(error_of("bad.txt", "{{#a}}x", {{"a", "1"}}).rfind("bad.txt: not a valid", 0), 0u);
  EXPECT_EQ(error_of("inc.txt", "{{> other}}", {}),
            "inc.txt: partials are not supported ({{> other}})");
}

// Every file in prompts/ uses {{name}}; none keeps the retired {name} syntax.
TEST(Template, OnePlaceholderSyntaxInAllPrompts) {
  const std::regex single(R"((^|[^{])\{[A-Za-z_]+\}([^}]|$))");
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(RAR_SOURCE_DIR "/prompts")) {
    if (entry.path().extension() != ".txt") continue;
    ++files;
    const std::string text = rar::read_file(entry.path());
    EXPECT_FALSE(std::regex_search(text, single)) << entry.path() << " has a {name} placeholder";
  }
  EXPECT_GE(files, 10);
}

}  // namespace
