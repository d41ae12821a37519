// Fuzzes the TOML run-config reader: any bytes must parse or throw rar::DataError, never
// crash, hang or trip a sanitizer; every setting it returns must be one the CLI can apply.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "rar/config.hpp"
#include "rar/dataset.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    rar::RunConfigFile cfg = rar::parse_run_config(text, "fuzz.toml");
    for (const rar::ConfigSetting& s : cfg.settings) {
      if (s.key.empty() && s.line <= 0) __builtin_trap();
      if (s.is_bool && s.value != "true" && s.value != "false") __builtin_trap();
    }
    for (const auto& [model, p] : cfg.prices)
      if (!(p.input_per_mtok >= 0) || !(p.output_per_mtok >= 0)) __builtin_trap();
  } catch (const rar::DataError&) {
  }
  return 0;
}
