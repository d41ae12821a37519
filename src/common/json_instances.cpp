// The one instantiation of what json_instances.hpp declares extern.
#include "common/json_instances.hpp"

template class nlohmann::detail::serializer<nlohmann::json>;
template class nlohmann::detail::json_sax_dom_parser<nlohmann::json>;
template class nlohmann::detail::json_sax_dom_callback_parser<nlohmann::json>;
template class nlohmann::detail::lexer<nlohmann::json, rar::json_instances::StringInput>;
template class nlohmann::detail::parser<nlohmann::json, rar::json_instances::StringInput>;
template class nlohmann::detail::lexer<nlohmann::json, rar::json_instances::ViewInput>;
template class nlohmann::detail::parser<nlohmann::json, rar::json_instances::ViewInput>;
