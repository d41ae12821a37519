// Fuzzes the model-output parser: any text must parse or report why, never crash, hang or
// trip a sanitizer; whatever it returns must satisfy the validation contract.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "rar/parse.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  for (int parts : {2, 19}) {
    rar::ParseResult r = rar::parse_connections(text, "Fuzz/item", parts);
    for (const auto& [a, b] : r.prediction.edges)
      if (a < 0 || b >= parts || a >= b) __builtin_trap();
    if (!r.ok() && !r.prediction.edges.empty()) __builtin_trap();
  }
  return 0;
}
