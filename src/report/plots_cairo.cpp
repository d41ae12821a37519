// PNG plots of a report, drawn with cairo (the only file that includes it). Colours are the
// Okabe-Ito colour-blind-safe palette for methods and greys for the floors, so a floor is
// never mistaken for a method. Output bytes depend only on the report (no timestamps).
// Built into librar_plot.so; plots.cpp forwards write_plots here (plots_plugin.hpp).
#include <cairo.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <set>
#include <stdexcept>

#include "rar/report.hpp"
#include "report/plots_plugin.hpp"

namespace rar {
namespace {

struct Rgb {
  double r, g, b;
};

Rgb method_colour(std::size_t i) {
  static const Rgb palette[] = {{0.00, 0.45, 0.70}, {0.90, 0.62, 0.00}, {0.00, 0.62, 0.45},
                                {0.84, 0.37, 0.00}, {0.80, 0.47, 0.65}, {0.34, 0.71, 0.91},
                                {0.55, 0.35, 0.17}, {0.45, 0.20, 0.55}};
  return palette[i % std::size(palette)];
}

Rgb floor_colour(std::size_t i) {
  static const Rgb greys[] = {{0.25, 0.25, 0.25}, {0.55, 0.55, 0.55}, {0.75, 0.75, 0.75}};
  return greys[i % std::size(greys)];
}

// "102 items", or when methods are scored on fewer (--item-set own), that they are.
std::string items_caption(const Report& r) {
  bool same = true;
  for (const auto& m : r.methods) same &= m.board.overall.items == r.items;
  return fmt::format("{} items{}", r.items, same ? "" : ", each method on those it was run on");
}

// Colours by position among methods and among floors, in report order.
std::vector<Rgb> colours(const Report& r) {
  std::vector<Rgb> out;
  std::size_t m = 0, f = 0;
  for (const auto& mr : r.methods) out.push_back(mr.floor ? floor_colour(f++) : method_colour(m++));
  return out;
}

// A cairo image surface with a plot area and the helpers every chart needs.
class Canvas {
 public:
  static constexpr double kWidth = 960, kHeight = 540;
  static constexpr double kLeft = 75, kTop = 55, kBottom = 80;
  double right_margin = 230;  // room for the legend

  Canvas() {
    surface_ = cairo_image_surface_create(CAIRO_FORMAT_RGB24, int(kWidth), int(kHeight));
    cr_ = cairo_create(surface_);
    cairo_set_source_rgb(cr_, 1, 1, 1);
    cairo_paint(cr_);
    cairo_select_font_face(cr_, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  }
  ~Canvas() {
    cairo_destroy(cr_);
    cairo_surface_destroy(surface_);
  }
  Canvas(const Canvas&) = delete;
  Canvas& operator=(const Canvas&) = delete;

  cairo_t* cr() { return cr_; }
  double x0() const { return kLeft; }
  double x1() const { return kWidth - right_margin; }
  double y0() const { return kHeight - kBottom; }  // bottom of the plot area
  double y1() const { return kTop; }
  double ymap(double v) const { return y0() - v * (y0() - y1()); }  // v in [0, 1]

  void colour(const Rgb& c, double alpha = 1) { cairo_set_source_rgba(cr_, c.r, c.g, c.b, alpha); }

  // Text anchored at (x, y): ax 0 left, 0.5 centre, 1 right; ay likewise, 0 top, 1 baseline.
  void text(const std::string& s, double x, double y, double size, double ax, double ay,
            bool bold = false, double angle = 0) {
    cairo_save(cr_);
    cairo_select_font_face(cr_, "DejaVu Sans", CAIRO_FONT_SLANT_NORMAL,
                           bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr_, size);
    cairo_text_extents_t e;
    cairo_text_extents(cr_, s.c_str(), &e);
    cairo_translate(cr_, x, y);
    cairo_rotate(cr_, angle);
    cairo_move_to(cr_, -ax * e.x_advance, (1 - ay) * -e.y_bearing);  // baseline offset
    cairo_show_text(cr_, s.c_str());
    cairo_restore(cr_);
  }
  double text_width(const std::string& s, double size) {
    cairo_set_font_size(cr_, size);
    cairo_text_extents_t e;
    cairo_text_extents(cr_, s.c_str(), &e);
    return e.x_advance;
  }

  void line(double xa, double ya, double xb, double yb, double width) {
    cairo_set_line_width(cr_, width);
    cairo_move_to(cr_, xa, ya);
    cairo_line_to(cr_, xb, yb);
    cairo_stroke(cr_);
  }

  void title(const std::string& t, const std::string& subtitle) {
    cairo_set_source_rgb(cr_, 0, 0, 0);
    text(t, kWidth / 2 - right_margin / 2 + kLeft / 2, 24, 17, 0.5, 1, true);
    cairo_set_source_rgb(cr_, 0.35, 0.35, 0.5);
    text(subtitle, kWidth / 2 - right_margin / 2 + kLeft / 2, 43, 11.5, 0.5, 1);
  }

  // Y axis from 0 to 1 with grid lines every 0.1 and labels every 0.2.
  void y_axis(const std::string& label) {
    for (int i = 0; i <= 10; ++i) {
      double y = ymap(i / 10.0);
      cairo_set_source_rgb(cr_, 0.9, 0.9, 0.9);
      line(x0(), y, x1(), y, 1);
      if (i % 2 == 0) {
        cairo_set_source_rgb(cr_, 0.2, 0.2, 0.2);
        text(fmt::format("{:.1f}", i / 10.0), x0() - 8, y, 12, 1, 0.5);
      }
    }
    cairo_set_source_rgb(cr_, 0, 0, 0);
    line(x0(), y0(), x0(), y1(), 1.2);
    line(x0(), y0(), x1(), y0(), 1.2);
    text(label, 24, (y0() + y1()) / 2, 14, 0.5, 1, false, -M_PI / 2);
  }

  // Legend entries at the right: a swatch (filled box, or a marker drawn by the caller).
  void legend(const std::vector<std::pair<std::string, Rgb>>& entries, const std::string& header,
              const std::vector<std::string>& notes = {}) {
    double x = x1() + 20, y = y1() + 4;
    cairo_set_source_rgb(cr_, 0, 0, 0);
    text(header, x, y, 13, 0, 0, true);
    y += 22;
    for (const auto& [name, c] : entries) {
      colour(c);
      cairo_rectangle(cr_, x, y, 16, 12);
      cairo_fill(cr_);
      cairo_set_source_rgb(cr_, 0, 0, 0);
      text(shorten(name, 26), x + 24, y + 6, 12, 0, 0.5);
      y += 20;
    }
    y += 6;
    cairo_set_source_rgb(cr_, 0.3, 0.3, 0.3);
    for (const auto& n : notes) {
      text(n, x, y, 11, 0, 0);
      y += 16;
    }
  }

  static std::string shorten(const std::string& s, std::size_t n) {
    return s.size() <= n ? s : s.substr(0, n - 3) + "...";
  }

  void write(const std::filesystem::path& path) {
    cairo_surface_flush(surface_);
    if (cairo_surface_write_to_png(surface_, path.string().c_str()) != CAIRO_STATUS_SUCCESS)
      throw std::runtime_error("cannot write plot " + path.string());
  }

 private:
  cairo_surface_t* surface_ = nullptr;
  cairo_t* cr_ = nullptr;
};

struct Group {
  std::string label;
  int count = 0;
};

// Grouped bars: for each group, one bar per method with its interval as a whisker.
void bar_chart(const Report& r, const std::vector<Group>& groups,
               const std::function<const Interval*(const MethodReport&, const std::string&)>& get,
               const std::string& title, const std::string& xlabel,
               const std::filesystem::path& file) {
  Canvas c;
  c.title(title, fmt::format("{}; whiskers: {:.0f}% bootstrap interval over the group's items",
                             items_caption(r), 100 * r.bootstrap.level));
  c.y_axis("F1 (macro over items)");
  const auto cols = colours(r);
  const double gw = (c.x1() - c.x0()) / std::max<std::size_t>(1, groups.size());
  const double bw = gw * 0.8 / std::max<std::size_t>(1, r.methods.size());
  cairo_t* cr = c.cr();
  for (std::size_t g = 0; g < groups.size(); ++g) {
    const double gx = c.x0() + g * gw + gw * 0.1;
    for (std::size_t m = 0; m < r.methods.size(); ++m) {
      const Interval* i = get(r.methods[m], groups[g].label);
      if (!i) continue;
      const double x = gx + m * bw;
      c.colour(cols[m]);
      cairo_rectangle(cr, x + 1, c.ymap(i->estimate), bw - 2, c.y0() - c.ymap(i->estimate));
      cairo_fill(cr);
      cairo_set_source_rgb(cr, 0, 0, 0);
      const double xm = x + bw / 2, cap = std::min(5.0, bw / 3);
      c.line(xm, c.ymap(i->low), xm, c.ymap(i->high), 1.2);
      c.line(xm - cap, c.ymap(i->low), xm + cap, c.ymap(i->low), 1.2);
      c.line(xm - cap, c.ymap(i->high), xm + cap, c.ymap(i->high), 1.2);
    }
    cairo_set_source_rgb(cr, 0, 0, 0);
    const double cx = c.x0() + g * gw + gw / 2;
    c.text(groups[g].label, cx, c.y0() + 8, 13, 0.5, 0);
    cairo_set_source_rgb(cr, 0.35, 0.35, 0.5);
    c.text(fmt::format("n = {}", groups[g].count), cx, c.y0() + 27, 11, 0.5, 0);
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  c.text(xlabel, (c.x0() + c.x1()) / 2, Canvas::kHeight - 22, 14, 0.5, 0);
  std::vector<std::pair<std::string, Rgb>> entries;
  for (std::size_t m = 0; m < r.methods.size(); ++m)
    entries.push_back(
        {r.methods[m].board.method + (r.methods[m].floor ? " (floor)" : ""), cols[m]});
  c.legend(entries, "Method", {"greys: trivial floors", "(no model)"});
  c.write(file);
}

// A small marker: circle for ours, hollow diamond for the paper's figure.
void marker(cairo_t* cr, double x, double y, bool hollow_diamond) {
  if (hollow_diamond) {
    cairo_move_to(cr, x, y - 7);
    cairo_line_to(cr, x + 7, y);
    cairo_line_to(cr, x, y + 7);
    cairo_line_to(cr, x - 7, y);
    cairo_close_path(cr);
    cairo_set_line_width(cr, 2);
    cairo_stroke(cr);
  } else {
    cairo_arc(cr, x, y, 5.5, 0, 2 * M_PI);
    cairo_fill(cr);
  }
}

void precision_recall_plot(const Report& r, const std::filesystem::path& file) {
  Canvas c;
  c.title("Precision against recall per method",
          fmt::format("{}; bars: {:.0f}% bootstrap intervals; dashed: F1 iso-lines",
                      items_caption(r), 100 * r.bootstrap.level));
  c.y_axis("Precision (macro)");
  cairo_t* cr = c.cr();
  auto xmap = [&](double v) { return c.x0() + v * (c.x1() - c.x0()); };
  for (int i = 0; i <= 10; ++i) {
    cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
    c.line(xmap(i / 10.0), c.y0(), xmap(i / 10.0), c.y1(), 1);
    if (i % 2 == 0) {
      cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
      c.text(fmt::format("{:.1f}", i / 10.0), xmap(i / 10.0), c.y0() + 8, 12, 0.5, 0);
    }
  }
  // F1 iso-lines: precision = F R / (2R - F) for R > F/2.
  const double dash[] = {4, 4};
  for (double f : {0.2, 0.4, 0.6, 0.8}) {
    cairo_set_source_rgb(cr, 0.7, 0.7, 0.7);
    cairo_set_dash(cr, dash, 2, 0);
    cairo_set_line_width(cr, 1);
    bool started = false;
    for (int s = 0; s <= 400; ++s) {
      double rec = f / 2 + (1 - f / 2) * s / 400.0 + 1e-9;
      double p = f * rec / (2 * rec - f);
      if (p > 1) continue;
      started ? cairo_line_to(cr, xmap(rec), c.ymap(p)) : cairo_move_to(cr, xmap(rec), c.ymap(p));
      started = true;
    }
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0);
    cairo_set_source_rgb(cr, 0.55, 0.55, 0.55);
    c.text(fmt::format("F1={:.1f}", f), xmap(1) - 4, c.ymap(f / (2 - f)) - 4, 10, 1, 1);
  }
  const auto cols = colours(r);
  bool any_paper = false;
  for (std::size_t m = 0; m < r.methods.size(); ++m) {
    const auto& mr = r.methods[m];
    const Interval& p = mr.overall.at(Metric::kPrecision);
    const Interval& rc = mr.overall.at(Metric::kRecall);
    c.colour(cols[m], 0.8);
    c.line(xmap(rc.low), c.ymap(p.estimate), xmap(rc.high), c.ymap(p.estimate), 1.5);
    c.line(xmap(rc.estimate), c.ymap(p.low), xmap(rc.estimate), c.ymap(p.high), 1.5);
    c.colour(cols[m]);
    marker(cr, xmap(rc.estimate), c.ymap(p.estimate), false);
    if (!mr.paper_key.empty() && r.paper.contains("main_results")) {
      const auto& pj = r.paper["main_results"][mr.paper_key];
      marker(cr, xmap(pj["recall"].get<double>()), c.ymap(pj["precision"].get<double>()), true);
      any_paper = true;
    }
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  c.text("Recall (macro)", (c.x0() + c.x1()) / 2, Canvas::kHeight - 22, 14, 0.5, 0);
  std::vector<std::pair<std::string, Rgb>> entries;
  for (std::size_t m = 0; m < r.methods.size(); ++m)
    entries.push_back(
        {r.methods[m].board.method + (r.methods[m].floor ? " (floor)" : ""), cols[m]});
  std::vector<std::string> notes{"dot: ours"};
  if (any_paper) {
    notes.push_back("hollow diamond: the");
    notes.push_back("paper's published figure");
  }
  c.legend(entries, "Method", notes);
  c.write(file);
}

// F1 against k for every (method, retrieval) run at two or more values of k.
bool k_plot(const Report& r, const std::filesystem::path& file) {
  std::map<std::pair<std::string, std::string>, std::vector<const MethodReport*>> series;
  for (const auto& mr : r.methods)
    if (!mr.floor && mr.k > 0) series[{mr.method, mr.retrieval}].push_back(&mr);
  std::erase_if(series, [](const auto& s) {
    std::set<int> ks;
    for (const auto* mr : s.second) ks.insert(mr->k);
    return ks.size() < 2;
  });
  if (series.empty()) return false;
  std::set<int> ks;
  for (const auto& [key, v] : series)
    for (const auto* mr : v) ks.insert(mr->k);
  const nlohmann::json* paper_k = r.paper.contains("k_ablation") ? &r.paper["k_ablation"] : nullptr;
  if (paper_k)
    for (const auto& [k, v] : (*paper_k)["k"].items()) ks.insert(std::stoi(k));
  const int kmin = *ks.begin(), kmax = *ks.rbegin();

  Canvas c;
  c.title("Effect of the number of retrieved examples k",
          fmt::format("{}; whiskers: {:.0f}% bootstrap intervals", items_caption(r),
                      100 * r.bootstrap.level));
  c.y_axis("F1 (macro over items)");
  cairo_t* cr = c.cr();
  auto xmap = [&](int k) {
    return kmax == kmin ? (c.x0() + c.x1()) / 2
                        : c.x0() + 40 + (k - kmin) * (c.x1() - c.x0() - 80) / double(kmax - kmin);
  };
  for (int k : ks) {
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    c.text(fmt::format("k = {}", k), xmap(k), c.y0() + 8, 12, 0.5, 0);
  }
  std::vector<std::pair<std::string, Rgb>> entries;
  std::size_t s = 0;
  for (const auto& [key, runs] : series) {
    auto sorted = runs;
    std::sort(sorted.begin(), sorted.end(), [](auto* a, auto* b) { return a->k < b->k; });
    Rgb col = method_colour(s++);
    c.colour(col);
    cairo_set_line_width(cr, 2.5);
    for (std::size_t i = 0; i < sorted.size(); ++i) {
      double x = xmap(sorted[i]->k), y = c.ymap(sorted[i]->overall.at(Metric::kF1).estimate);
      i ? cairo_line_to(cr, x, y) : cairo_move_to(cr, x, y);
    }
    cairo_stroke(cr);
    for (const auto* mr : sorted) {
      const Interval& f = mr->overall.at(Metric::kF1);
      double x = xmap(mr->k);
      c.line(x, c.ymap(f.low), x, c.ymap(f.high), 1.5);
      c.line(x - 5, c.ymap(f.low), x + 5, c.ymap(f.low), 1.5);
      c.line(x - 5, c.ymap(f.high), x + 5, c.ymap(f.high), 1.5);
      marker(cr, x, c.ymap(f.estimate), false);
    }
    entries.push_back({key.first + (key.second.empty() ? "" : " " + key.second), col});
  }
  if (paper_k) {
    const double dash[] = {6, 4};
    cairo_set_source_rgb(cr, 0.4, 0.4, 0.4);
    cairo_set_dash(cr, dash, 2, 0);
    cairo_set_line_width(cr, 2);
    bool first = true;
    for (const auto& [k, v] : (*paper_k)["k"].items()) {
      double x = xmap(std::stoi(k)), y = c.ymap(v["f1"].get<double>());
      first ? cairo_move_to(cr, x, y) : cairo_line_to(cr, x, y);
      first = false;
    }
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0);
    entries.push_back(
        {"paper (" + (*paper_k)["method"].get<std::string>() + ", dashed)", {0.4, 0.4, 0.4}});
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  c.text("Retrieved examples k", (c.x0() + c.x1()) / 2, Canvas::kHeight - 22, 14, 0.5, 0);
  c.legend(entries, "Method, retrieval");
  c.write(file);
  return true;
}

std::vector<std::pair<std::string, std::string>> draw_plots(
    const Report& r, const std::vector<std::string>& part_buckets,
    const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  std::vector<std::pair<std::string, std::string>> out;
  if (r.methods.empty()) return out;

  std::vector<Group> buckets;  // the report's items per group (a method may have fewer)
  for (const auto& b : part_buckets)
    if (auto it = r.items_by_bucket.find(b); it != r.items_by_bucket.end())
      buckets.push_back({b, it->second});
  bar_chart(
      r, buckets,
      [](const MethodReport& m, const std::string& g) -> const Interval* {
        auto it = m.f1_by_bucket.find(g);
        return it == m.f1_by_bucket.end() ? nullptr : &it->second;
      },
      "F1 by number of parts", "Parts per item", dir / "f1_by_parts.png");
  out.push_back({"f1_by_parts.png", "F1 by part-count bucket per method, with intervals."});

  std::vector<Group> cats;
  for (const auto& [cat, n] : r.items_by_category) cats.push_back({cat, n});
  std::stable_sort(cats.begin(), cats.end(),
                   [](const Group& a, const Group& b) { return a.count > b.count; });
  bar_chart(
      r, cats,
      [](const MethodReport& m, const std::string& g) -> const Interval* {
        auto it = m.f1_by_category.find(g);
        return it == m.f1_by_category.end() ? nullptr : &it->second;
      },
      "F1 by category", "Category", dir / "f1_by_category.png");
  out.push_back({"f1_by_category.png", "F1 by furniture category per method, with intervals."});

  precision_recall_plot(r, dir / "precision_recall.png");
  out.push_back({"precision_recall.png",
                 "Macro precision against macro recall per method (the paper's figure as a "
                 "hollow diamond where it reports the same configuration)."});

  if (k_plot(r, dir / "k_ablation.png"))
    out.push_back({"k_ablation.png", "F1 against the number of retrieved examples k."});
  return out;
}

const report_detail::PlotPluginTable kTable{
    {report_detail::PlotPluginTable::kAbi, sizeof(report_detail::PlotPluginTable)}, draw_plots};

}  // namespace
}  // namespace rar

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_plot_plugin() {
  return &rar::kTable.header;
}
