// Hand-made datasets for the predictor tests: boxes written as OBJ files in a temporary
// dataset dir with a main_data.json, loaded through the real Dataset and mesh loaders.
// (tests/fixture_dataset.hpp is the fixed dataset with valid manuals for the run suites.)
#pragma once

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "fixture_dataset.hpp"  // box_obj, write_text
#include "rar/dataset.hpp"

namespace rar::test {

struct FixturePart {
  std::string obj;  // empty: the part has no mesh file
};

struct FixtureItem {
  std::string category = "Chair";
  std::string name;
  std::vector<FixturePart> parts;
  std::vector<std::pair<int, int>> connections;
};

// Writes the dataset under `root` (created) and returns it loaded.
inline Dataset write_dataset(const std::filesystem::path& root,
                             const std::vector<FixtureItem>& items) {
  std::string json = "[";
  for (std::size_t k = 0; k < items.size(); ++k) {
    const auto& it = items[k];
    const int n = static_cast<int>(it.parts.size());
    json += (k ? ",\n" : "\n") + main_data_entry(it.category, it.name, n, it.connections);
    for (int p = 0; p < n; ++p) {
      if (it.parts[p].obj.empty()) continue;
      char file[16];
      std::snprintf(file, sizeof file, "%02d.obj", p);
      write_text(root / "parts" / it.category / it.name / file, it.parts[p].obj);
    }
    write_text(root / "pdfs" / it.category / it.name / "0.pdf", "%PDF-1.4\n%%EOF\n");
  }
  json += "\n]\n";
  write_text(root / "main_data.json", json);
  return Dataset::load(root);
}

}  // namespace rar::test
