// A tiny hand-made dataset in the official layout, written by the test into its own
// temporary directory, so that the suites that need *some* items (the runner, the request
// builder) run on every machine, with or without the real data:
//
//   <root>/main_data.json                      6 items in 2 categories (below)
//   <root>/parts/<Category>/<name>/NN.obj      one box per part, in its assembled pose
//   <root>/pdfs/<Category>/<name>/0.pdf        a valid two-page manual (cover, one step)
//
// Every byte is written by code here and is the same on every run; nothing is committed
// and nothing comes from the real dataset. The boxes of two parts touch exactly when the
// ground truth connects them, so the geometric predictor finds the truth.
#pragma once

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "rar/dataset.hpp"
#include "support.hpp"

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

inline void write_text(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

// A valid PDF 1.4 of one page per entry of `pages` (each a list of text lines, the first
// set large as a title), with `boxes` filled rectangles on the last page so that pages of
// different items look different. The xref offsets are computed, so poppler opens it
// without repairing it.
inline std::string fixture_pdf(const std::vector<std::vector<std::string>>& pages, int boxes) {
  auto escape = [](const std::string& t) {
    std::string s;
    for (char c : t) {
      if (c == '(' || c == ')' || c == '\\') s += '\\';
      s += c;
    }
    return s;
  };
  std::string pdf = "%PDF-1.4\n";
  std::vector<std::size_t> offsets;  // of objects 1..n
  auto object = [&](const std::string& body) {
    offsets.push_back(pdf.size());
    pdf += std::to_string(offsets.size()) + " 0 obj\n" + body + "\nendobj\n";
  };
  const int n = static_cast<int>(pages.size());
  std::string kids;
  for (int p = 0; p < n; ++p) kids += (p ? " " : "") + std::to_string(4 + 2 * p) + " 0 R";
  object("<< /Type /Catalog /Pages 2 0 R >>");
  object("<< /Type /Pages /Kids [" + kids + "] /Count " + std::to_string(n) + " >>");
  object("<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>");
  for (int p = 0; p < n; ++p) {
    object("<< /Type /Page /Parent 2 0 R /MediaBox [0 0 300 200] /Contents " +
           std::to_string(5 + 2 * p) + " 0 R /Resources << /Font << /F1 3 0 R >> >> >>");
    std::string content;
    for (std::size_t l = 0; l < pages[p].size(); ++l)
      content += "BT /F1 " + std::string(l ? "12" : "20") + " Tf 20 " +
                 std::to_string(160 - 24 * static_cast<int>(l)) + " Td (" + escape(pages[p][l]) +
                 ") Tj ET\n";
    if (p == n - 1)
      for (int b = 0; b < boxes; ++b)
        content += "0.2 0.3 0.6 rg " + std::to_string(20 + 50 * b) + " 20 " + std::to_string(40) +
                   " " + std::to_string(20 + 10 * b) + " re f\n";
    object("<< /Length " + std::to_string(content.size()) + " >>\nstream\n" + content +
           "endstream");
  }
  const std::size_t xref = pdf.size();
  pdf += "xref\n0 " + std::to_string(offsets.size() + 1) + "\n0000000000 65535 f \n";
  for (std::size_t off : offsets) {
    char entry[32];
    std::snprintf(entry, sizeof entry, "%010zu 00000 n \n", off);
    pdf += entry;
  }
  pdf += "trailer\n<< /Size " + std::to_string(offsets.size() + 1) +
         " /Root 1 0 R >>\nstartxref\n" + std::to_string(xref) + "\n%%EOF\n";
  return pdf;
}

// One item of main_data.json in the official layout: parts 0..parts_ct-1 as the assembly
// tree and `connections` as connection_relation. Shared by every fixture that writes one.
inline std::string main_data_entry(const std::string& category, const std::string& name,
                                   int parts_ct,
                                   const std::vector<std::pair<int, int>>& connections) {
  std::string json = "{\"category\": \"" + category + "\", \"name\": \"" + name +
                     "\", \"parts_ct\": " + std::to_string(parts_ct) + ", \"assembly_tree\": [";
  for (int p = 0; p < parts_ct; ++p) json += (p ? ", " : "") + std::to_string(p);
  json += "], \"connection_relation\": [";
  for (std::size_t c = 0; c < connections.size(); ++c)
    json += (c ? ", [" : "[") + std::to_string(connections[c].first) + ", " +
            std::to_string(connections[c].second) + "]";
  return json + "]}";
}

// The fixture dataset in a fresh TempDir of its own (removed with the object).
class FixtureDataset {
 public:
  struct Part {
    Point lo, hi;  // the part's box, in metres
  };
  struct ItemSpec {
    std::string category, name;
    std::vector<Part> parts;
    std::vector<std::pair<int, int>> connections;  // i < j
  };

  // The items, in main_data.json order: 3 Chairs and 3 Tables of 2 to 5 parts, all with
  // connected ground truth, so each has two peers of its category and five of all.
  static const std::vector<ItemSpec>& items() {
    // A seat or top slab 0.40 x 0.40 at height h, and posts standing under its corners.
    static const auto slab = [](double h) { return Part{{0, 0, h}, {.4, .4, h + .04}}; };
    static const auto post = [](double x, double y, double h) {
      return Part{{x, y, 0}, {x + .04, y + .04, h}};
    };
    static const std::vector<ItemSpec> specs = {
        {"Chair", "tiny", {slab(.45), post(0, 0, .45), post(.36, .36, .45)}, {{0, 1}, {0, 2}}},
        {"Chair",
         "small",
         {slab(.45), post(0, 0, .45), post(.36, .36, .45), {{0, .36, .49}, {.4, .4, .9}}},
         {{0, 1}, {0, 2}, {0, 3}}},
        {"Chair",
         "stool",
         {{{0, 0, 0}, {.3, .3, .05}},
          {{.13, .13, .05}, {.17, .17, .6}},
          {{0, 0, .6}, {.3, .3, .64}}},
         {{0, 1}, {1, 2}}},
        {"Table",
         "mini",
         {slab(.7), post(0, 0, .7), post(.36, 0, .7), post(.18, .36, .7)},
         {{0, 1}, {0, 2}, {0, 3}}},
        {"Table",
         "low",
         {slab(.3), post(0, 0, .3), post(.36, 0, .3), post(0, .36, .3), post(.36, .36, .3)},
         {{0, 1}, {0, 2}, {0, 3}, {0, 4}}},
        {"Table",
         "side",
         {slab(.5), {{.18, .18, .04}, {.22, .22, .5}}, {{.1, .1, 0}, {.3, .3, .04}}},
         {{0, 1}, {1, 2}}},
    };
    return specs;
  }

  // "Category/name" of the first n items (all when n < 0), comma-joined for --items.
  static std::string ids(int n = -1) {
    std::string s;
    for (int k = 0; k < static_cast<int>(items().size()) && (n < 0 || k < n); ++k)
      s += (k ? "," : "") + items()[k].category + "/" + items()[k].name;
    return s;
  }

  FixtureDataset() {
    std::string json = "[";
    for (std::size_t k = 0; k < items().size(); ++k) {
      const ItemSpec& it = items()[k];
      const int n = static_cast<int>(it.parts.size());
      json += (k ? ",\n" : "\n") + main_data_entry(it.category, it.name, n, it.connections);
      const std::filesystem::path parts = root() / "parts" / it.category / it.name;
      for (int p = 0; p < n; ++p) {
        char file[16];
        std::snprintf(file, sizeof file, "%02d.obj", p);
        write_text(parts / file, box_obj(it.parts[p].lo, it.parts[p].hi));
      }
      write_text(root() / "pdfs" / it.category / it.name / "0.pdf",
                 fixture_pdf({{it.category + " " + it.name, "Assembly instructions",
                               std::to_string(n) + " parts"},
                              {"Step 1", "Join the parts of " + it.name}},
                             n));
    }
    json += "\n]\n";
    write_text(root() / "main_data.json", json);
  }

  const std::filesystem::path& root() const { return dir_.path(); }
  Dataset load() const { return Dataset::load(root()); }

 private:
  TempDir dir_;
};

}  // namespace rar::test
