#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>

#include "rar/config.hpp"
#include "rar/dataset.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

int line_of(const toml::node& node) { return static_cast<int>(node.source().begin.line); }

[[noreturn]] void shape_error(const std::string& source, const toml::node& node,
                              const std::string& key, const std::string& why) {
  throw DataError(fmt::format("{}:{}: {}: {}", source, line_of(node), key, why));
}

// A scalar's text; nullopt for tables, arrays and dates.
std::optional<std::string> scalar_text(const toml::node& node) {
  if (auto s = node.value_exact<std::string>()) return *s;
  if (auto b = node.as_boolean()) return b->get() ? "true" : "false";
  if (auto i = node.as_integer()) return std::to_string(i->get());
  if (auto f = node.as_floating_point()) return fmt::format("{}", f->get());
  return std::nullopt;
}

ConfigSetting setting_of(const std::string& source, const std::string& key,
                         const toml::node& node) {
  ConfigSetting s;
  s.key = key;
  s.line = line_of(node);
  s.is_bool = node.is_boolean();
  if (auto text = scalar_text(node)) {
    s.value = *text;
  } else if (const toml::array* a = node.as_array()) {
    for (const toml::node& el : *a) {
      auto t = scalar_text(el);
      if (!t) shape_error(source, el, key, "a list may hold only strings, numbers and booleans");
      s.value += (s.value.empty() ? "" : ",") + *t;
    }
  } else {
    shape_error(source, node, key, "must be a string, number, boolean or array");
  }
  return s;
}

double price_field(const std::string& source, const std::string& model, const toml::node& node,
                   const std::string& field) {
  std::optional<double> v = node.value<double>();  // integers are accepted too
  if (!v || !std::isfinite(*v) || *v < 0)
    shape_error(source, node, "prices." + model + "." + field,
                "must be a non-negative number (USD per million tokens)");
  return *v;
}

void read_prices(const std::string& source, const toml::node& node, RunConfigFile& out) {
  const toml::table* prices = node.as_table();
  if (!prices) shape_error(source, node, "prices", "must be a table of [prices.\"model\"]");
  for (const auto& [m, entry] : *prices) {
    const std::string model(m.str());
    const toml::table* t = entry.as_table();
    if (!t) shape_error(source, entry, "prices." + model, "must be a table");
    ModelPrice p;
    for (const auto& [f, value] : *t) {
      const std::string field(f.str());
      if (field == "input_per_mtok")
        p.input_per_mtok = price_field(source, model, value, field);
      else if (field == "output_per_mtok")
        p.output_per_mtok = price_field(source, model, value, field);
      else
        shape_error(source, value, "prices." + model + "." + field,
                    "unknown (a price has input_per_mtok and output_per_mtok)");
    }
    out.prices[model] = p;
  }
}

// TOML 1.0 allows non-ASCII text only inside strings and comments. toml++ 3.3 (Debian 12)
// reaches __builtin_unreachable() (undefined behaviour) when it meets some non-ASCII code
// points elsewhere (found by fuzz_config: U+0309 at the start of a line), so such text is
// refused here first, with the position, before toml++ sees it.
void check_ascii_outside_strings(std::string_view text, const std::string& source) {
  int line = 1, column = 1;
  std::size_t i = 0;
  auto advance = [&](std::size_t n) {
    for (std::size_t k = 0; k < n && i < text.size(); ++k, ++i) {
      if (text[i] == '\n') {
        ++line;
        column = 1;
      } else if ((static_cast<unsigned char>(text[i]) & 0xC0) != 0x80) {
        ++column;
      }
    }
  };
  auto at = [&](std::string_view s) { return text.substr(i, s.size()) == s; };
  while (i < text.size()) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c == '#') {  // a comment runs to the end of the line
      while (i < text.size() && text[i] != '\n') advance(1);
    } else if (at("\"\"\"") || at("\'\'\'")) {  // multi-line string
      const std::string_view close = text.substr(i, 3);
      advance(3);
      while (i < text.size() && !at(close)) advance(text[i] == '\\' && close[0] == '"' ? 2 : 1);
      advance(3);
    } else if (c == '"' || c == '\'') {  // one-line string; only basic strings escape
      advance(1);
      while (i < text.size() && text[i] != static_cast<char>(c) && text[i] != '\n')
        advance(text[i] == '\\' && c == '"' ? 2 : 1);
      advance(1);
    } else if (c >= 0x80) {
      throw DataError(
          fmt::format("{}:{}:{}: a non-ASCII character outside a string or comment "
                      "(TOML allows them only in quotes)",
                      source, line, column));
    } else {
      advance(1);
    }
  }
}

}  // namespace

RunConfigFile parse_run_config(std::string_view text, const std::string& source) {
  check_ascii_outside_strings(text, source);
  toml::table table;
  try {
    table = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw DataError(fmt::format("{}:{}:{}: {}", source, e.source().begin.line,
                                e.source().begin.column, std::string(e.description())));
  }
  RunConfigFile out;
  for (const auto& [k, node] : table) {
    const std::string key(k.str());
    if (key == "prices")
      read_prices(source, node, out);
    else
      out.settings.push_back(setting_of(source, key, node));
  }
  // toml::table is ordered by key; file order makes the first error the first in the file.
  std::stable_sort(out.settings.begin(), out.settings.end(),
                   [](const ConfigSetting& a, const ConfigSetting& b) { return a.line < b.line; });
  return out;
}

RunConfigFile read_run_config(const std::filesystem::path& file) {
  std::string text;
  try {
    text = read_file(file);
  } catch (const std::runtime_error& e) {
    throw DataError(std::string("config file: ") + e.what());
  }
  return parse_run_config(text, file.string());
}

}  // namespace rar
