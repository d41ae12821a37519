// Fuzzes the predictions/results JSONL reader and validation: any input either parses or
// throws DataError.
#include <spdlog/spdlog.h>

#include <cstddef>
#include <cstdint>
#include <string>

#include "rar/metrics.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::off);  // the torn-line warning would flood the log
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  try {
    for (const auto& raw : rar::parse_predictions(text, "fuzz.jsonl")) {
      rar::Prediction p = rar::validate_prediction(raw, 12);
      for (const auto& [a, b] : p.edges)
        if (a < 0 || b >= 12 || a >= b) __builtin_trap();  // validation broke its contract
    }
  } catch (const rar::DataError&) {
  }
  return 0;
}
