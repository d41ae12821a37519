#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>
#include <utility>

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
      else if (field == "cached_input_per_mtok")
        p.cached_input_per_mtok = price_field(source, model, value, field);
      else if (field == "batch_input_per_mtok")
        p.batch_input_per_mtok = price_field(source, model, value, field);
      else if (field == "batch_output_per_mtok")
        p.batch_output_per_mtok = price_field(source, model, value, field);
      else
        shape_error(source, value, "prices." + model + "." + field,
                    "unknown (a price has input_per_mtok, output_per_mtok and optionally "
                    "cached_input_per_mtok, batch_input_per_mtok, batch_output_per_mtok)");
    }
    out.prices[model] = p;
  }
}

// One UTF-8 code point at text[i]: its value and length, or length 0 when ill-formed.
std::pair<char32_t, std::size_t> decode_utf8(std::string_view text, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(text[i + k]); };
  const unsigned char c = b(0);
  const std::size_t n = c >= 0xF0 && c <= 0xF4  ? 4
                        : c >= 0xE0 && c < 0xF0 ? 3
                        : c >= 0xC2 && c < 0xE0 ? 2
                                                : 0;
  if (n == 0 || i + n > text.size()) return {0, 0};
  char32_t cp = c & (0x7F >> n);
  for (std::size_t k = 1; k < n; ++k) {
    if ((b(k) & 0xC0) != 0x80) return {0, 0};
    cp = (cp << 6) | (b(k) & 0x3F);
  }
  const char32_t least[] = {0, 0, 0x80, 0x800, 0x10000};
  if (cp < least[n] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return {0, 0};
  return {cp, n};
}

// toml++ 3.3 (Debian 12) reaches __builtin_unreachable(), undefined behaviour, on some
// non-ASCII code points (found by fuzz_config: U+0309 where whitespace may stand, and
// inside a date followed by quotes). So toml++ is only ever given ASCII: comments are
// blanked (nothing of them is used), non-ASCII text in "basic strings" becomes \uXXXX
// escapes (the same value once parsed), and non-ASCII anywhere else -- a 'literal string'
// or outside quotes, which TOML 1.0 forbids anyway -- or ill-formed UTF-8 is an error
// naming line and column. Whatever this scanner makes of broken input, toml++ sees ASCII.
std::string ascii_for_toml(std::string_view text, const std::string& source) {
  std::string out;
  out.reserve(text.size());
  int line = 1, column = 1;
  std::size_t i = 0;
  enum class In { kNothing, kComment, kString } in = In::kNothing;
  std::string_view close;  // what ends the string we are in: " ' """ or '''
  bool basic = false;      // a "basic" string (escapes, and non-ASCII turned into them)
  auto fail = [&](const std::string& why) {
    throw DataError(fmt::format("{}:{}:{}: {}", source, line, column, why));
  };
  auto at = [&](std::string_view s) { return text.substr(i, s.size()) == s; };
  auto take = [&](std::size_t n) {  // copies n ASCII bytes
    for (std::size_t k = 0; k < n && i < text.size(); ++k, ++i) {
      out += text[i];
      if (text[i] == '\n') {
        ++line;
        column = 1;
      } else {
        ++column;
      }
    }
  };
  while (i < text.size()) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c >= 0x80) {
      auto [cp, n] = decode_utf8(text, i);
      if (n == 0) fail("not UTF-8 text");
      if (in == In::kComment)
        out += ' ';
      else if (in == In::kString && basic)
        out += cp <= 0xFFFF ? fmt::format("\\u{:04X}", static_cast<unsigned>(cp))
                            : fmt::format("\\U{:08X}", static_cast<unsigned>(cp));
      else if (in == In::kNothing)
        fail(
            "a non-ASCII character outside a string or comment (TOML allows them only in "
            "quotes)");
      else
        fail("a non-ASCII character in a 'literal string' (write it in a \"basic string\")");
      i += n;
      ++column;
      continue;
    }
    if (in == In::kNothing) {
      if (c == '#') {
        in = In::kComment;
      } else if (c == '"' || c == '\'') {
        in = In::kString;
        basic = c == '"';
        close = at("\"\"\"") ? "\"\"\"" : at("'''") ? "'''" : basic ? "\"" : "'";
        take(close.size());
        continue;
      }
      take(1);
    } else if (in == In::kComment) {
      if (c == '\n') in = In::kNothing;
      take(1);
    } else if (basic && c == '\\' && i + 1 < text.size() &&
               static_cast<unsigned char>(text[i + 1]) < 0x80) {
      take(2);  // an escape: \" does not end the string
    } else if (at(close) || (close.size() == 1 && c == '\n')) {
      in = In::kNothing;
      take(at(close) ? close.size() : 1);
    } else {
      take(1);
    }
  }
  return out;
}

}  // namespace

RunConfigFile parse_run_config(std::string_view text, const std::string& source) {
  const std::string ascii = ascii_for_toml(text, source);
  toml::table table;
  try {
    table = toml::parse(ascii, source);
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
