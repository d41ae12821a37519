// Fuzzes the dataset loader on main_data.json text: any input must either load or throw
// DataError, never crash, hang or trip a sanitizer.
#include <cstddef>
#include <cstdint>
#include <string>

#include "rar/dataset.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  try {
    rar::Dataset ds = rar::Dataset::parse(text, "fuzz.json");
    for (const auto& item : ds.items()) {
      (void)item.candidate_pairs();
      (void)rar::part_bucket(item.parts_ct);
    }
  } catch (const rar::DataError&) {
  }
  return 0;
}
