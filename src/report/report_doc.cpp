// The report: rescoring of every run, intervals, paired tests, the paper-beside tables and
// the files people read (report.md, report.csv, numbers.csv, report.json).
#include <fmt/format.h>

#include <algorithm>
#include <optional>
#include <set>
#include <tuple>

#include "rar/report.hpp"
#include "rar/util.hpp"

namespace rar {
using nlohmann::json;

namespace {

std::string with_interval(const Interval& i, Metric m) {
  if (m == Metric::kExact)
    return fmt::format("{} [{}, {}]", percent1(i.estimate), percent1(i.low), percent1(i.high));
  return fmt::format("{} [{}, {}]", fmt3(i.estimate), fmt3(i.low), fmt3(i.high));
}

std::string plain(double x, Metric m) { return m == Metric::kExact ? percent1(x) : fmt3(x); }

// The paper's figure at j[path...], or "-" when it has none.
const json* paper_at(const json& paper, std::initializer_list<std::string> path) {
  const json* j = &paper;
  for (const auto& key : path) {
    if (!j->is_object() || !j->contains(key)) return nullptr;
    j = &(*j)[key];
  }
  return j;
}

std::string paper_cell(const json& paper, std::initializer_list<std::string> path, Metric m) {
  const json* j = paper_at(paper, path);
  return j && j->is_number() ? plain(j->get<double>(), m) : std::string("-");
}

// The paper's main-results key a run corresponds to: its method, when the paper reports
// it with the same settings (rag-images only at k = 3 within category).
std::string paper_key_of(const Run& run, const json& paper) {
  const json* main = paper_at(paper, {"main_results", run.method});
  if (!main) return "";
  if (main->contains("k") && run.k != 0 && run.k != (*main)["k"].get<int>()) return "";
  if (main->contains("retrieval") && !run.retrieval.empty() &&
      run.retrieval != (*main)["retrieval"].get<std::string>())
    return "";
  return run.method;
}

// Groups of a scoreboard's items (by bucket or category) with an F1 interval each.
template <typename KeyOf>
std::map<std::string, Interval> f1_intervals(const std::vector<ItemScore>& items, KeyOf key_of,
                                             const BootstrapOptions& o) {
  std::map<std::string, std::vector<double>> groups;
  for (const auto& s : items) groups[key_of(s)].push_back(s.f1);
  std::map<std::string, Interval> out;
  for (const auto& [k, v] : groups) out[k] = bootstrap_mean(v, o);
  return out;
}

std::vector<std::string> categories_by_count(const Report& r) {
  std::map<std::string, int> count;
  if (!r.methods.empty())
    for (const auto& [cat, a] : r.methods.front().board.by_category) count[cat] = a.items;
  std::vector<std::string> cats;
  for (const auto& [k, v] : count) cats.push_back(k);
  std::stable_sort(cats.begin(), cats.end(),
                   [&](const auto& a, const auto& b) { return count.at(a) > count.at(b); });
  return cats;
}

std::string bootstrap_note(const Report& r) {
  return fmt::format(
      "[a, b]: {:.0f}% percentile-bootstrap interval over items ({} resamples, seed {}).",
      100 * r.bootstrap.level, r.bootstrap.resamples, r.bootstrap.seed);
}

Table main_table(const Report& r) {
  const bool paper = !r.paper.is_null();
  Table t{"main_results", "Main results (paper Table 2)", {"Method", "Items"}};
  for (Metric m : all_metrics()) {
    t.columns.push_back(metric_label(m) + " [95% CI]");
    if (paper && m != Metric::kMcc) t.columns.push_back("Paper " + metric_label(m));
  }
  t.columns.push_back("Failed");
  for (const auto& mr : r.methods) {
    std::vector<std::string> row{mr.board.method, std::to_string(mr.board.overall.items)};
    for (Metric m : all_metrics()) {
      row.push_back(with_interval(mr.overall.at(m), m));
      if (paper && m != Metric::kMcc)
        row.push_back(mr.paper_key.empty()
                          ? "-"
                          : paper_cell(r.paper, {"main_results", mr.paper_key, metric_key(m)}, m));
    }
    row.push_back(std::to_string(mr.failed_items.size()));
    t.rows.push_back(row);
  }
  t.note = "Macro averages over items, rescored from the predicted edges. " + bootstrap_note(r) +
           " MCC: Matthews correlation over all n(n-1)/2 candidate pairs (the paper has none). " +
           "Failed: items whose status was not ok, scored as empty predictions.";
  if (paper)
    t.note += " Paper: the published GPT-4o figures (data/paper_results.json) on its 102 items.";
  std::string floors;
  for (const auto& mr : r.methods)
    if (mr.floor) floors += (floors.empty() ? "" : ", ") + mr.board.method;
  if (!floors.empty()) t.note += " Floors (no model): " + floors + ".";
  return t;
}

// F1 per group for every method, with intervals, and the paper's full-manual column.
Table group_table(const Report& r, const std::string& id, const std::string& title,
                  const std::string& key, const std::vector<std::string>& groups, bool buckets) {
  const std::string paper_section = buckets ? "by_parts" : "by_category";
  const std::string paper_groups = buckets ? "buckets" : "categories";
  const json* paper_method = paper_at(r.paper, {paper_section, "method"});
  Table t{id, title, {key, "Count"}};
  for (const auto& mr : r.methods) t.columns.push_back(mr.board.method + " F1");
  if (paper_method) t.columns.push_back("Paper F1 (" + paper_method->get<std::string>() + ")");
  for (const auto& g : groups) {
    std::vector<std::string> row{g};
    int count = 0;
    for (const auto& mr : r.methods) {
      const auto& agg = buckets ? mr.board.by_bucket : mr.board.by_category;
      if (auto it = agg.find(g); it != agg.end()) count = std::max(count, it->second.items);
    }
    row.push_back(std::to_string(count));
    for (const auto& mr : r.methods) {
      const auto& ci = buckets ? mr.f1_by_bucket : mr.f1_by_category;
      auto it = ci.find(g);
      row.push_back(it == ci.end() ? "-" : with_interval(it->second, Metric::kF1));
    }
    if (paper_method)
      row.push_back(paper_cell(r.paper, {paper_section, paper_groups, g, "f1"}, Metric::kF1));
    t.rows.push_back(row);
  }
  t.note = bootstrap_note(r) + " A group of 2 items has a wide interval; read it as such.";
  return t;
}

// The foundation's error-analysis table with the paper's row added.
Table error_table(const Report& r, const Table& base) {
  Table t = base;
  t.title = "Error analysis, micro totals (paper Table 5)";
  const json* e = paper_at(r.paper, {"error_analysis"});
  if (e && e->contains("tp")) {
    long gt = (*e)["ground_truth"], pred = (*e)["predicted"], tp = (*e)["tp"], fn = (*e)["fn"],
         fp = (*e)["fp"];
    t.rows.push_back({"Paper (" + (*e)["method"].get<std::string>() + ")", std::to_string(gt),
                      std::to_string(pred), std::to_string(tp), percent1(double(tp) / gt),
                      std::to_string(fn), percent1(double(fn) / gt), std::to_string(fp),
                      percent1(double(fp) / pred)});
  }
  return t;
}

// k ablation (paper Table 6): every run with k > 0, by method, retrieval and k.
std::optional<Table> k_table(const Report& r) {
  std::vector<const MethodReport*> rows;
  for (const auto& mr : r.methods)
    if (!mr.floor && mr.k > 0) rows.push_back(&mr);
  if (rows.empty()) return std::nullopt;
  std::stable_sort(rows.begin(), rows.end(), [](const auto* a, const auto* b) {
    return std::tie(a->method, a->retrieval, a->k) < std::tie(b->method, b->retrieval, b->k);
  });
  const json* pk = paper_at(r.paper, {"k_ablation"});
  Table t{"k_ablation",
          "Effect of the number of retrieved examples k (paper Table 6)",
          {"Config", "k"}};
  const std::vector<Metric> ms{Metric::kF1, Metric::kPrecision, Metric::kRecall, Metric::kExact,
                               Metric::kMcc};
  for (Metric m : ms) {
    t.columns.push_back(metric_label(m) + " [95% CI]");
    if (pk && m != Metric::kMcc) t.columns.push_back("Paper " + metric_label(m));
  }
  for (const auto* mr : rows) {
    const bool comparable = pk && mr->method == (*pk)["method"].get<std::string>() &&
                            (mr->retrieval.empty() || mr->retrieval == (*pk)["retrieval"]);
    std::vector<std::string> row{mr->board.method, std::to_string(mr->k)};
    for (Metric m : ms) {
      row.push_back(with_interval(mr->overall.at(m), m));
      if (pk && m != Metric::kMcc)
        row.push_back(comparable ? paper_cell(*pk, {"k", std::to_string(mr->k), metric_key(m)}, m)
                                 : "-");
    }
    t.rows.push_back(row);
  }
  t.note = bootstrap_note(r);
  return t;
}

const PairedTest* find_paired(const Report& r, const std::string& a, const std::string& b,
                              Metric m) {
  for (const auto& t : r.paired)
    if (t.a == a && t.b == b && t.metric == m) return &t;
  return nullptr;
}

// Within vs cross category retrieval (paper Table 7) for each (method, k) run both ways.
std::optional<Table> retrieval_table(const Report& r) {
  Table t{"retrieval_strategy",
          "Within- vs cross-category retrieval (paper Table 7)",
          {"Config", "Strategy", "F1 [95% CI]", "Paper F1", "Exact [95% CI]", "Paper Exact"}};
  const json* ps = paper_at(r.paper, {"retrieval_strategy"});
  for (const auto& w : r.methods) {
    if (w.floor || w.retrieval != "within") continue;
    for (const auto& c : r.methods) {
      if (c.floor || c.retrieval != "cross" || c.method != w.method || c.k != w.k) continue;
      const bool comparable =
          ps && w.method == (*ps)["method"].get<std::string>() && w.k == (*ps)["k"].get<int>();
      for (const auto* mr : {&w, &c})
        t.rows.push_back(
            {mr->board.method, mr->retrieval,
             with_interval(mr->overall.at(Metric::kF1), Metric::kF1),
             comparable ? paper_cell(*ps, {mr->retrieval, "f1"}, Metric::kF1) : "-",
             with_interval(mr->overall.at(Metric::kExact), Metric::kExact),
             comparable ? paper_cell(*ps, {mr->retrieval, "exact"}, Metric::kExact) : "-"});
      const PairedTest* f1 = find_paired(r, c.board.method, w.board.method, Metric::kF1);
      const PairedTest* ex = find_paired(r, c.board.method, w.board.method, Metric::kExact);
      auto paper_diff = [&](const char* key) -> std::string {
        if (!comparable) return "-";
        double d = (*ps)["cross"][key].get<double>() - (*ps)["within"][key].get<double>();
        return key == std::string("exact") ? fmt::format("{:+.1f}%", 100 * d)
                                           : fmt::format("{:+.3f}", d);
      };
      auto diff = [](const PairedTest* p, Metric m) -> std::string {
        if (!p) return "-";
        const double s = m == Metric::kExact ? 100 : 1;
        const char* f = m == Metric::kExact ? "{:+.1f}% [{:+.1f}%, {:+.1f}%] p={:.3f}"
                                            : "{:+.3f} [{:+.3f}, {:+.3f}] p={:.3f}";
        return fmt::format(fmt::runtime(f), s * p->difference.estimate, s * p->difference.low,
                           s * p->difference.high, p->p_value);
      };
      t.rows.push_back({"", "cross - within", diff(f1, Metric::kF1), paper_diff("f1"),
                        diff(ex, Metric::kExact), paper_diff("exact")});
    }
  }
  if (t.rows.empty()) return std::nullopt;
  t.note = bootstrap_note(r) +
           " Differences: paired over the same items; p from a paired "
           "sign-flip permutation test.";
  return t;
}

Table paired_table(const Report& r) {
  Table t{"paired_tests",
          "Paired tests between methods (same items)",
          {"A", "B", "Metric", "A mean", "B mean", "A - B [95% CI]", "p (two-sided)", "Items"}};
  for (const auto& p : r.paired)
    t.rows.push_back({p.a, p.b, metric_label(p.metric), fmt3(p.mean_a), fmt3(p.mean_b),
                      fmt::format("{:+.3f} [{:+.3f}, {:+.3f}]", p.difference.estimate,
                                  p.difference.low, p.difference.high),
                      fmt::format("{:.4f}", p.p_value), std::to_string(p.items)});
  t.note = fmt::format(
      "Difference interval: paired percentile bootstrap over items; p: paired sign-flip "
      "permutation test ({} random sign assignments; the smallest reportable p is {:.4f}). "
      "No correction for multiple comparisons.",
      r.bootstrap.resamples, 1.0 / (1 + r.bootstrap.resamples));
  return t;
}

std::optional<Table> failed_table(const Report& r) {
  Table t{"failed_items",
          "Items that failed (scored as empty predictions)",
          {"Method", "Failed", "Items"}};
  for (const auto& mr : r.methods) {
    if (mr.failed_items.empty()) continue;
    std::string list;
    for (std::size_t i = 0; i < mr.failed_items.size() && i < 10; ++i)
      list += (i ? ", " : "") + mr.failed_items[i];
    if (mr.failed_items.size() > 10)
      list += fmt::format(", ... ({} more)", mr.failed_items.size() - 10);
    t.rows.push_back({mr.board.method, std::to_string(mr.failed_items.size()), list});
  }
  if (t.rows.empty()) return std::nullopt;
  return t;
}

std::vector<Table> report_tables(const Report& r) {
  std::vector<Scoreboard> boards;
  for (const auto& mr : r.methods) boards.push_back(mr.board);
  std::vector<Table> base = results_tables(boards, {});
  auto base_table = [&](const std::string& id) -> const Table* {
    for (const auto& t : base)
      if (t.id == id) return &t;
    return nullptr;
  };
  std::vector<Table> out{main_table(r)};
  out.push_back(group_table(r, "by_parts", "F1 by number of parts (paper Table 3)", "Parts",
                            part_bucket_names(), true));
  out.push_back(group_table(r, "by_category", "F1 by category (paper Table 4)", "Category",
                            categories_by_count(r), false));
  if (const Table* e = base_table("error_analysis")) out.push_back(error_table(r, *e));
  if (auto k = k_table(r)) out.push_back(*k);
  if (auto s = retrieval_table(r)) out.push_back(*s);
  if (r.methods.size() > 1) out.push_back(paired_table(r));
  if (const Table* v = base_table("validation")) out.push_back(*v);
  if (auto f = failed_table(r)) out.push_back(*f);
  return out;
}

json interval_json(const Interval& i) {
  return {{"estimate", i.estimate}, {"low", i.low}, {"high", i.high}};
}

}  // namespace

Report build_report(const std::vector<Run>& runs, std::size_t floors,
                    const std::vector<const Item*>& items, const ReportOptions& options) {
  Report r;
  r.title = options.title;
  r.items = static_cast<int>(items.size());
  r.bootstrap = options.bootstrap;
  r.paper = options.paper;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const Run& run = runs[i];
    MethodReport mr;
    mr.board = score_method(run.config, items, run.predictions);
    mr.floor = i + floors >= runs.size();
    mr.method = run.method;
    mr.k = run.k;
    mr.retrieval = run.retrieval;
    std::set<std::string> in_report;
    for (const Item* it : items) in_report.insert(it->id());
    for (const auto& f : run.failed_items)
      if (in_report.count(f)) mr.failed_items.push_back(f);
    for (Metric m : all_metrics())
      mr.overall[m] = bootstrap_mean(metric_values(mr.board.items, m), options.bootstrap);
    mr.f1_by_bucket = f1_intervals(
        mr.board.items, [](const ItemScore& s) { return part_bucket(s.parts_ct); },
        options.bootstrap);
    mr.f1_by_category = f1_intervals(
        mr.board.items, [](const ItemScore& s) { return s.category; }, options.bootstrap);
    if (!mr.floor && !options.paper.is_null()) mr.paper_key = paper_key_of(run, options.paper);
    r.methods.push_back(std::move(mr));
  }
  for (std::size_t a = 0; a < r.methods.size(); ++a)
    for (std::size_t b = a + 1; b < r.methods.size(); ++b)
      for (Metric m : {Metric::kF1, Metric::kExact, Metric::kMcc}) {
        PairedTest t = paired_test(metric_values(r.methods[a].board.items, m),
                                   metric_values(r.methods[b].board.items, m), options.bootstrap);
        t.a = r.methods[a].board.method;
        t.b = r.methods[b].board.method;
        t.metric = m;
        r.paired.push_back(t);
        // The retrieval table reads cross - within; store the reverse too when needed.
        if (r.methods[a].retrieval == "within" && r.methods[b].retrieval == "cross") {
          PairedTest rev = t;
          std::swap(rev.a, rev.b);
          std::swap(rev.mean_a, rev.mean_b);
          rev.difference = {-t.difference.estimate, -t.difference.high, -t.difference.low};
          r.paired.push_back(rev);
        }
      }
  r.tables = report_tables(r);
  return r;
}

json report_json(const Report& r) {
  json j = {{"format_version", kReportFormatVersion},
            {"title", r.title},
            {"items", r.items},
            {"bootstrap",
             {{"resamples", r.bootstrap.resamples},
              {"seed", r.bootstrap.seed},
              {"level", r.bootstrap.level},
              {"interval", "percentile bootstrap over items"},
              {"paired_p_value", "paired sign-flip permutation test, two-sided"}}},
            {"methods", json::array()},
            {"paired", json::array()}};
  for (const auto& mr : r.methods) {
    json m = scoreboards_json({mr.board})["methods"][0];
    m["config"] = mr.board.method;
    m["method"] = mr.method;
    m["k"] = mr.k;
    m["retrieval"] = mr.retrieval;
    m["floor"] = mr.floor;
    m["failed_items"] = mr.failed_items;
    m["paper_key"] = mr.paper_key;
    for (Metric k : all_metrics()) m["intervals"][metric_key(k)] = interval_json(mr.overall.at(k));
    for (const auto& [g, i] : mr.f1_by_bucket) m["f1_intervals_by_parts"][g] = interval_json(i);
    for (const auto& [g, i] : mr.f1_by_category)
      m["f1_intervals_by_category"][g] = interval_json(i);
    j["methods"].push_back(m);
  }
  for (const auto& p : r.paired)
    j["paired"].push_back({{"a", p.a},
                           {"b", p.b},
                           {"metric", metric_key(p.metric)},
                           {"items", p.items},
                           {"mean_a", p.mean_a},
                           {"mean_b", p.mean_b},
                           {"difference", interval_json(p.difference)},
                           {"p_value", p.p_value}});
  j["tables"] = json::parse(render_tables(r.tables, TableFormat::kJson))["tables"];
  j["paper"] = r.paper;
  return j;
}

std::string report_numbers_csv(const Report& r) {
  std::string out =
      fmt::format("# rar-eval report numbers, format_version {}\n", kReportFormatVersion);
  out += "table,row,column,value,low,high\n";
  auto quote = [](const std::string& s) {
    if (s.find_first_of(",\"\n") == std::string::npos) return s;
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  auto line = [&](const std::string& t, const std::string& row, const std::string& col, double v,
                  std::optional<Interval> i) {
    out += fmt::format("{},{},{},{:.6f}", t, quote(row), quote(col), v);
    out += i ? fmt::format(",{:.6f},{:.6f}\n", i->low, i->high) : std::string(",,\n");
  };
  for (const auto& mr : r.methods) {
    const std::string& m = mr.board.method;
    for (Metric k : all_metrics())
      line("main_results", m, metric_key(k), mr.overall.at(k).estimate, mr.overall.at(k));
    line("main_results", m, "items", mr.board.overall.items, std::nullopt);
    line("main_results", m, "failed", mr.failed_items.size(), std::nullopt);
    line("error_analysis", m, "tp", mr.board.overall.tp, std::nullopt);
    line("error_analysis", m, "fp", mr.board.overall.fp, std::nullopt);
    line("error_analysis", m, "fn", mr.board.overall.fn, std::nullopt);
    for (const auto& [g, i] : mr.f1_by_bucket) line("by_parts", m, g + " f1", i.estimate, i);
    for (const auto& [g, i] : mr.f1_by_category) line("by_category", m, g + " f1", i.estimate, i);
  }
  for (const auto& p : r.paired) {
    std::string row = p.a + " vs " + p.b;
    line("paired_tests", row, metric_key(p.metric) + " difference", p.difference.estimate,
         p.difference);
    line("paired_tests", row, metric_key(p.metric) + " p_value", p.p_value, std::nullopt);
  }
  return out;
}

void write_report(const Report& r, const std::filesystem::path& dir) {
  auto plots = write_plots(r, dir);
  std::string md = "# " + r.title + "\n\n";
  md += fmt::format("Items: {}. Methods: ", r.items);
  std::string runs, floors;
  for (const auto& mr : r.methods)
    (mr.floor ? floors : runs) +=
        ((mr.floor ? floors : runs).empty() ? "" : ", ") + mr.board.method;
  md += (runs.empty() ? "none (floors only)" : runs) +
        ". Floors: " + (floors.empty() ? "none" : floors) + ".\n\n";
  md +=
      "Every figure is rescored here from the predicted edges against the dataset's ground "
      "truth. " +
      bootstrap_note(r) +
      " The paper's published figures stand beside ours where "
      "the paper reports the same configuration. Every number is also in report.csv, "
      "numbers.csv and report.json.\n\n";
  md += render_tables(r.tables, TableFormat::kMarkdown);
  if (!plots.empty()) md += "## Plots\n\n";
  for (const auto& [file, caption] : plots)
    md += "![" + caption + "](" + file + ")\n\n" + caption + "\n\n";
  write_file_atomic(dir / "report.md", md);
  write_file_atomic(dir / "report.csv", render_tables(r.tables, TableFormat::kCsv));
  write_file_atomic(dir / "numbers.csv", report_numbers_csv(r));
  write_file_atomic(dir / "report.json", report_json(r).dump(2) + "\n");
}

}  // namespace rar
