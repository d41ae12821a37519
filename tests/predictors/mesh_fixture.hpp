// Hand-made datasets for the predictor tests: boxes written as OBJ files in a temporary
// dataset dir with a main_data.json, loaded through the real Dataset and mesh loaders.
#pragma once

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "rar/dataset.hpp"

namespace rar::test {

using Point = std::array<double, 3>;

// A box from `lo` to `hi`, optionally rotated about the z axis by `angle` (radians) around
// its centre and then shifted by `offset`: 8 vertices, 12 outward triangles.
inline std::string box_obj(Point lo, Point hi, double angle = 0, Point offset = {0, 0, 0}) {
  std::string s = "# test box\no box\n";
  const Point c{(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2};
  for (int k = 0; k < 8; ++k) {
    Point p{(k & 1) ? hi[0] : lo[0], (k & 2) ? hi[1] : lo[1], (k & 4) ? hi[2] : lo[2]};
    const double x = p[0] - c[0], y = p[1] - c[1];
    p[0] = c[0] + std::cos(angle) * x - std::sin(angle) * y + offset[0];
    p[1] = c[1] + std::sin(angle) * x + std::cos(angle) * y + offset[1];
    p[2] += offset[2];
    char line[128];
    std::snprintf(line, sizeof line, "v %.9f %.9f %.9f\n", p[0], p[1], p[2]);
    s += line;
  }
  // Faces as quads (1-based), split into triangles by the loader.
  s += "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
  return s;
}

struct FixturePart {
  std::string obj;  // empty: the part has no mesh file
};

struct FixtureItem {
  std::string category = "Chair";
  std::string name;
  std::vector<FixturePart> parts;
  std::vector<std::pair<int, int>> connections;
};

inline void write_text(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

// Writes the dataset under `root` (created) and returns it loaded.
inline Dataset write_dataset(const std::filesystem::path& root,
                             const std::vector<FixtureItem>& items) {
  std::string json = "[";
  for (std::size_t k = 0; k < items.size(); ++k) {
    const auto& it = items[k];
    const int n = static_cast<int>(it.parts.size());
    json += (k ? ",\n" : "\n") + std::string("{\"category\": \"") + it.category +
            "\", \"name\": \"" + it.name + "\", \"parts_ct\": " + std::to_string(n) +
            ", \"assembly_tree\": [";
    for (int p = 0; p < n; ++p) json += (p ? ", " : "") + std::to_string(p);
    json += "], \"connection_relation\": [";
    for (std::size_t c = 0; c < it.connections.size(); ++c)
      json += (c ? ", [" : "[") + std::to_string(it.connections[c].first) + ", " +
              std::to_string(it.connections[c].second) + "]";
    json += "]}";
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
