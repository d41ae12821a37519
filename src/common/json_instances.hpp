// nlohmann/json's parser (for std::string and std::string_view input) and serializer,
// declared instantiated elsewhere: in json_instances.cpp, once. Every stage's files get
// this header through the precompiled header (CMakeLists.txt, rar_pch), so that a file
// that calls json::parse or dump() does not compile the parser and serializer again (about
// 2 s and 1 s of CPU per file at -O2; docs/PERFORMANCE.md, "Build"). Files built without
// it (the suites, RAR_PCH=OFF) instantiate them themselves, as the library intends.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace rar::json_instances {
using StringInput = nlohmann::detail::iterator_input_adapter<std::string::const_iterator>;
using ViewInput = nlohmann::detail::iterator_input_adapter<std::string_view::const_iterator>;
}  // namespace rar::json_instances

extern template class nlohmann::detail::serializer<nlohmann::json>;
extern template class nlohmann::detail::json_sax_dom_parser<nlohmann::json>;
extern template class nlohmann::detail::json_sax_dom_callback_parser<nlohmann::json>;
extern template class nlohmann::detail::lexer<nlohmann::json, rar::json_instances::StringInput>;
extern template class nlohmann::detail::parser<nlohmann::json, rar::json_instances::StringInput>;
extern template class nlohmann::detail::lexer<nlohmann::json, rar::json_instances::ViewInput>;
extern template class nlohmann::detail::parser<nlohmann::json, rar::json_instances::ViewInput>;
