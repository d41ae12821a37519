// The report: rescoring of every run, intervals, paired tests, the paper-beside tables and
// the files people read (report.md, report.csv, numbers.csv, report.json).
#include <fmt/format.h>

#include <algorithm>
#include <optional>
#include <set>
#include <stdexcept>
#include <tuple>

#include "rar/report.hpp"
#include "rar/util.hpp"

namespace rar {
using nlohmann::json;

namespace {

TableCell with_interval(const Interval& i, Metric m) {
  const MetricSpec& s = m.spec();
  return TableCell::interval(i.estimate, i.low, i.high,
                             fmt::format("{} [{}, {}]", format_metric(s, i.estimate),
                                         format_metric(s, i.low), format_metric(s, i.high)));
}

TableCell plain(double x, Metric m) { return metric_cell(m.spec(), x); }

// The paper's figure at j[path...], or "-" when it has none.
const json* paper_at(const json& paper, std::initializer_list<std::string> path) {
  const json* j = &paper;
  for (const auto& key : path) {
    if (!j->is_object() || !j->contains(key)) return nullptr;
    j = &(*j)[key];
  }
  return j;
}

TableCell paper_cell(const json& paper, std::initializer_list<std::string> path, Metric m) {
  const json* j = paper_at(paper, path);
  return j && j->is_number() ? plain(j->get<double>(), m) : TableCell::none();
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

// A sampled run's rows: the mean over samples (`mr`, its board the mean) with two-level
// intervals and per-item means, then "+maj" and "+best" scored as runs of one sample.
std::vector<MethodReport> sampled_reports(MethodReport mr, const SampledScores& s,
                                          const BootstrapOptions& o) {
  mr.samples = s.samples;
  mr.within_item_sd_f1 = s.within_item_sd_f1;
  const std::vector<ItemScore>& items = s.per_sample.front().items;
  for (Metric m : all_metrics()) {
    const std::vector<std::vector<double>> values = sample_values(s, m.spec());
    mr.overall[m] = bootstrap_two_level(values, o);
    if (!m.spec().paired) continue;
    const std::vector<double> means = item_means(values);
    for (std::size_t i = 0; i < items.size(); ++i)
      mr.item_means[metric_key(m)][items[i].item] = means[i];
  }
  // F1 per group, two-level: each group's items with their samples.
  const std::vector<std::vector<double>> f1 = sample_values(s, Metric::kF1.spec());
  auto groups = [&](auto key_of) {
    std::map<std::string, std::vector<std::vector<double>>> g;
    for (std::size_t i = 0; i < items.size(); ++i) g[key_of(items[i])].push_back(f1[i]);
    std::map<std::string, Interval> out;
    for (const auto& [k, v] : g) out[k] = bootstrap_two_level(v, o);
    return out;
  };
  mr.f1_by_bucket = groups([](const ItemScore& x) { return part_bucket(x.parts_ct); });
  mr.f1_by_category = groups([](const ItemScore& x) { return x.category; });
  std::vector<MethodReport> out;
  for (const auto& [board, reducer] :
       {std::pair{&s.majority, "majority"}, std::pair{&s.best, "best"}}) {
    MethodReport x;
    x.board = *board;
    x.floor = mr.floor;
    x.method = mr.method;
    x.k = mr.k;
    x.retrieval = mr.retrieval;
    x.source = mr.source;
    x.missing_items = board->missing_items;
    x.sample_reducer = reducer;  // no paper figure: the paper has one sample
    for (Metric m : all_metrics()) x.overall[m] = bootstrap_mean(metric_values(board->items, m), o);
    x.f1_by_bucket = f1_intervals(
        board->items, [](const ItemScore& v) { return part_bucket(v.parts_ct); }, o);
    x.f1_by_category = f1_intervals(
        board->items, [](const ItemScore& v) { return v.category; }, o);
    out.push_back(std::move(x));
  }
  out.insert(out.begin(), std::move(mr));
  return out;
}

// What a paired test compares of a method on `common` items: the per-item values, or for a
// sampled run the per-item means over samples.
std::vector<double> paired_values(const MethodReport& mr, const std::vector<ItemScore>& common,
                                  Metric m) {
  if (mr.samples <= 1) return metric_values(common, m);
  const auto& means = mr.item_means.at(metric_key(m));
  std::vector<double> out;
  for (const ItemScore& s : common) out.push_back(means.at(s.item));
  return out;
}

std::vector<std::string> categories_by_count(const Report& r) {
  const std::map<std::string, int>& count = r.items_by_category;
  std::vector<std::string> cats;
  for (const auto& [k, v] : count) cats.push_back(k);
  std::stable_sort(cats.begin(), cats.end(),
                   [&](const auto& a, const auto& b) { return count.at(a) > count.at(b); });
  return cats;
}

// What the report's items are and what each method is scored on, for report.md and notes.
std::string item_set_note(const Report& r) {
  switch (r.item_set) {
    case ItemSet::kOwn:
      return fmt::format(
          "Item set: own (--item-set own): each method is scored on the items it was run on "
          "(those its results have a line for; for a predictions file, those it names), out "
          "of the report's {} items; the Items column says how many.",
          r.items);
    case ItemSet::kIntersection:
      return fmt::format(
          "Item set: intersection (--item-set intersection): every method is scored on the {} "
          "items all runs have.",
          r.items);
    case ItemSet::kUnion:
      return fmt::format(
          "Item set: union (--item-set union): every method is scored on all {} items; items "
          "a run has no line for are scored as empty predictions and counted in the Missing "
          "column.",
          r.items);
  }
  return "";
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
    if (paper && m.spec().in_paper) t.columns.push_back("Paper " + metric_label(m));
  }
  t.columns.push_back("Failed");
  const bool union_set = r.item_set == ItemSet::kUnion;
  if (union_set) t.columns.push_back("Missing");
  for (const auto& mr : r.methods) {
    TableRow row{mr.board.method, TableCell::count(mr.board.overall.items)};
    for (Metric m : all_metrics()) {
      row.push_back(with_interval(mr.overall.at(m), m));
      if (paper && m.spec().in_paper)
        row.push_back(mr.paper_key.empty()
                          ? TableCell::none()
                          : paper_cell(r.paper, {"main_results", mr.paper_key, metric_key(m)}, m));
    }
    row.push_back(TableCell::count(long(mr.failed_items.size())));
    if (union_set) row.push_back(TableCell::count(long(mr.missing_items.size())));
    t.rows.push_back(row);
  }
  t.note =
      "Macro averages over the items each method is scored on (Items), rescored from the "
      "predicted edges. " +
      item_set_note(r) + " " + bootstrap_note(r) +
      " MCC: Matthews correlation over all n(n-1)/2 candidate pairs (the paper has none). " +
      "Failed: of those items, the ones whose status was not ok: a truncated answer is "
      "scored on its complete entries, any other as an empty prediction." +
      (union_set ? " Missing: of those items, the ones the run has no line for, scored as "
                   "empty predictions."
                 : "");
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
  bool partial = false;
  for (const auto& g : groups) {
    TableRow row{g};
    const auto& counts = buckets ? r.items_by_bucket : r.items_by_category;
    const auto c = counts.find(g);
    const int count = c == counts.end() ? 0 : c->second;
    row.push_back(TableCell::count(count));
    for (const auto& mr : r.methods) {
      const auto& ci = buckets ? mr.f1_by_bucket : mr.f1_by_category;
      const auto& agg = buckets ? mr.board.by_bucket : mr.board.by_category;
      auto it = ci.find(g);
      auto n = agg.find(g);
      TableCell v = it == ci.end() ? TableCell::none() : with_interval(it->second, Metric::kF1);
      if (it != ci.end() && n != agg.end() && n->second.items != count) {
        v.text += fmt::format(" (n={})", n->second.items);  // a method scored on fewer items
        partial = true;
      }
      row.push_back(v);
    }
    if (paper_method)
      row.push_back(paper_cell(r.paper, {paper_section, paper_groups, g, "f1"}, Metric::kF1));
    t.rows.push_back(row);
  }
  t.note = bootstrap_note(r) + " A group of 2 items has a wide interval; read it as such.";
  if (partial)
    t.note +=
        " Count: the report's items in the group; (n=...): the items of the group a "
        "method is scored on, when fewer; -: none.";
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
    t.rows.push_back({"Paper (" + (*e)["method"].get<std::string>() + ")", TableCell::count(gt),
                      TableCell::count(pred), TableCell::count(tp), share_cell(tp, gt),
                      TableCell::count(fn), share_cell(fn, gt), TableCell::count(fp),
                      share_cell(fp, pred)});
  }
  return t;
}

// k ablation (paper Table 6): every run with k > 0, by method, retrieval and k.
std::optional<Table> k_table(const Report& r) {
  std::vector<const MethodReport*> rows;
  for (const auto& mr : r.methods)
    if (!mr.floor && mr.k > 0 && mr.sample_reducer.empty()) rows.push_back(&mr);
  if (rows.empty()) return std::nullopt;
  std::stable_sort(rows.begin(), rows.end(), [](const auto* a, const auto* b) {
    return std::tie(a->method, a->retrieval, a->k) < std::tie(b->method, b->retrieval, b->k);
  });
  const json* pk = paper_at(r.paper, {"k_ablation"});
  Table t{"k_ablation",
          "Effect of the number of retrieved examples k (paper Table 6)",
          {"Config", "k", "Items"}};
  for (Metric m : all_metrics()) {
    t.columns.push_back(metric_label(m) + " [95% CI]");
    if (pk && m.spec().in_paper) t.columns.push_back("Paper " + metric_label(m));
  }
  for (const auto* mr : rows) {
    const bool comparable = pk && mr->method == (*pk)["method"].get<std::string>() &&
                            (mr->retrieval.empty() || mr->retrieval == (*pk)["retrieval"]);
    TableRow row{mr->board.method, TableCell::count(mr->k),
                 TableCell::count(mr->board.overall.items)};
    for (Metric m : all_metrics()) {
      row.push_back(with_interval(mr->overall.at(m), m));
      if (pk && m.spec().in_paper)
        row.push_back(comparable ? paper_cell(*pk, {"k", std::to_string(mr->k), metric_key(m)}, m)
                                 : TableCell::none());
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
  Table t{
      "retrieval_strategy",
      "Within- vs cross-category retrieval (paper Table 7)",
      {"Config", "Strategy", "Items", "F1 [95% CI]", "Paper F1", "Exact [95% CI]", "Paper Exact"}};
  const json* ps = paper_at(r.paper, {"retrieval_strategy"});
  for (const auto& w : r.methods) {
    if (w.floor || w.retrieval != "within" || !w.sample_reducer.empty()) continue;
    for (const auto& c : r.methods) {
      if (c.floor || c.retrieval != "cross" || c.method != w.method || c.k != w.k ||
          !c.sample_reducer.empty())
        continue;
      const bool comparable =
          ps && w.method == (*ps)["method"].get<std::string>() && w.k == (*ps)["k"].get<int>();
      for (const auto* mr : {&w, &c})
        t.rows.push_back(
            {mr->board.method, mr->retrieval, TableCell::count(mr->board.overall.items),
             with_interval(mr->overall.at(Metric::kF1), Metric::kF1),
             comparable ? paper_cell(*ps, {mr->retrieval, metric_key(Metric::kF1)}, Metric::kF1)
                        : TableCell::none(),
             with_interval(mr->overall.at(Metric::kExact), Metric::kExact),
             comparable
                 ? paper_cell(*ps, {mr->retrieval, metric_key(Metric::kExact)}, Metric::kExact)
                 : TableCell::none()});
      const PairedTest* f1 = find_paired(r, c.board.method, w.board.method, Metric::kF1);
      const PairedTest* ex = find_paired(r, c.board.method, w.board.method, Metric::kExact);
      auto paper_diff = [&](Metric m) -> TableCell {
        if (!comparable) return TableCell::none();
        const std::string key = metric_key(m);
        double d = (*ps)["cross"][key].get<double>() - (*ps)["within"][key].get<double>();
        return TableCell::number(
            d, m.spec().percent ? fmt::format("{:+.1f}%", 100 * d) : fmt::format("{:+.3f}", d));
      };
      auto diff = [](const PairedTest* p, Metric m) -> TableCell {
        if (!p || !p->tested()) return TableCell::none();
        const bool percent = m.spec().percent;
        const double s = percent ? 100 : 1;
        const char* f = percent ? "{:+.1f}% [{:+.1f}%, {:+.1f}%] p={:.3f}"
                                : "{:+.3f} [{:+.3f}, {:+.3f}] p={:.3f}";
        // JSON: the difference and its interval; p is in the paired_tests table.
        return TableCell::interval(
            p->difference.estimate, p->difference.low, p->difference.high,
            fmt::format(fmt::runtime(f), s * p->difference.estimate, s * p->difference.low,
                        s * p->difference.high, p->p_value));
      };
      t.rows.push_back({"", "cross - within", TableCell::count(f1 ? f1->items : 0),
                        diff(f1, Metric::kF1), paper_diff(Metric::kF1), diff(ex, Metric::kExact),
                        paper_diff(Metric::kExact)});
    }
  }
  if (t.rows.empty()) return std::nullopt;
  t.note = bootstrap_note(r) +
           " Differences: paired over the items both configs have (Items); p from a paired "
           "sign-flip permutation test.";
  return t;
}

Table paired_table(const Report& r) {
  Table t{"paired_tests",
          "Paired tests between methods (on the items both have)",
          {"A", "B", "Metric", "Items", "A mean", "B mean", "A - B [95% CI]", "p (two-sided)"}};
  bool untested = false;
  for (const auto& p : r.paired) {
    if (!p.tested()) {
      untested = true;
      t.rows.push_back({p.a, p.b, metric_label(p.metric), TableCell::count(0), TableCell::none(),
                        TableCell::none(), TableCell::none(), TableCell::none()});
      continue;
    }
    t.rows.push_back(
        {p.a, p.b, metric_label(p.metric), TableCell::count(p.items),
         TableCell::number(p.mean_a, fmt3(p.mean_a)), TableCell::number(p.mean_b, fmt3(p.mean_b)),
         TableCell::interval(p.difference.estimate, p.difference.low, p.difference.high,
                             fmt::format("{:+.3f} [{:+.3f}, {:+.3f}]", p.difference.estimate,
                                         p.difference.low, p.difference.high)),
         TableCell::number(p.p_value, fmt::format("{:.4f}", p.p_value))});
  }
  t.note = fmt::format(
      "Each pair is compared on the items both methods were scored on and have a line for "
      "(Items; missing items are never paired), so A mean and B mean can differ from the main "
      "table. Difference interval: paired percentile bootstrap over those items; p: paired "
      "sign-flip permutation test ({} random sign assignments; the smallest reportable p is "
      "{:.4f}). No correction for multiple comparisons.",
      r.bootstrap.resamples, 1.0 / (1 + r.bootstrap.resamples));
  if (untested) t.note += " Items 0: the two runs share no item; no test.";
  return t;
}

// The items of each method listed by `member` (failed or missing), the first ten by name.
std::optional<Table> item_list_table(const Report& r, const std::string& id,
                                     const std::string& title, const std::string& column,
                                     std::vector<std::string> MethodReport::*member) {
  Table t{id, title, {"Method", column, "Items"}};
  for (const auto& mr : r.methods) {
    const auto& items = mr.*member;
    if (items.empty()) continue;
    std::string list;
    for (std::size_t i = 0; i < items.size() && i < 10; ++i) list += (i ? ", " : "") + items[i];
    if (items.size() > 10) list += fmt::format(", ... ({} more)", items.size() - 10);
    t.rows.push_back({mr.board.method, TableCell::count(long(items.size())), list});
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
  {
    std::vector<SampleRow> rows;
    for (std::size_t i = 0; i < r.methods.size(); ++i) {
      const MethodReport& mr = r.methods[i];
      if (mr.samples <= 1 || i + 2 >= r.methods.size()) continue;
      rows.push_back({mr.board.method, mr.samples, mr.overall.at(Metric::kF1), mr.within_item_sd_f1,
                      r.methods[i + 1].board.overall.f1, r.methods[i + 2].board.overall.f1});
    }
    if (auto t = samples_table(rows)) out.push_back(*t);
  }
  if (const Table* v = base_table("validation")) out.push_back(*v);
  if (auto f = item_list_table(
          r, "failed_items",
          "Items that did not end ok (truncated: scored on their complete entries; others: empty)",
          "Failed", &MethodReport::failed_items))
    out.push_back(*f);
  if (auto m = item_list_table(r, "missing_items",
                               "Items a run has no line for (--item-set union: scored as empty "
                               "predictions)",
                               "Missing", &MethodReport::missing_items))
    out.push_back(*m);
  return out;
}

json interval_json(const Interval& i) {
  return {{"estimate", i.estimate}, {"low", i.low}, {"high", i.high}};
}

}  // namespace

ItemSet parse_item_set(const std::string& s) {
  if (s == "own") return ItemSet::kOwn;
  if (s == "intersection") return ItemSet::kIntersection;
  if (s == "union") return ItemSet::kUnion;
  throw std::invalid_argument("unknown item set '" + s + "' (expected own, intersection or union)");
}

std::string item_set_name(ItemSet s) {
  switch (s) {
    case ItemSet::kOwn:
      return "own";
    case ItemSet::kIntersection:
      return "intersection";
    case ItemSet::kUnion:
      return "union";
  }
  return "";
}

Report build_report(const std::vector<Run>& runs, std::size_t floors,
                    const std::vector<const Item*>& items, const ReportOptions& options) {
  Report r;
  r.title = options.title;
  r.item_set = options.item_set;
  r.bootstrap = options.bootstrap;
  r.paper = options.paper;
  // The items a run has (a line for its config, or named by its predictions file).
  auto has = [](const Run& run, const Item* it) { return run.predictions.count(it->id()) > 0; };
  std::vector<const Item*> report_items = items;
  if (options.item_set == ItemSet::kIntersection) {
    report_items.clear();
    for (const Item* it : items)
      if (std::all_of(runs.begin(), runs.end(), [&](const Run& run) { return has(run, it); }))
        report_items.push_back(it);
    if (report_items.empty() && !runs.empty())
      throw DataError(fmt::format(
          "--item-set intersection: no item of the report's {} is common to all {} runs",
          items.size(), runs.size()));
  }
  r.items = static_cast<int>(report_items.size());
  for (const Item* it : report_items) {
    ++r.items_by_bucket[part_bucket(it->parts_ct)];
    ++r.items_by_category[it->category];
  }
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const Run& run = runs[i];
    std::vector<const Item*> scored;
    for (const Item* it : report_items)
      if (options.item_set == ItemSet::kUnion || has(run, it)) scored.push_back(it);
    if (std::none_of(scored.begin(), scored.end(), [&](const Item* it) { return has(run, it); }))
      throw DataError(fmt::format("run '{}' has none of the report's {} items", run.config,
                                  report_items.size()));
    MethodReport mr;
    std::optional<SampledScores> sampled;
    if (run.samples.size() > 1) sampled = score_samples(run.config, scored, run.samples);
    mr.board = sampled ? sampled->mean : score_method(run.config, scored, run.predictions);
    mr.floor = i + floors >= runs.size();
    mr.method = run.method;
    mr.k = run.k;
    mr.retrieval = run.retrieval;
    mr.source = run.source;
    mr.missing_items = mr.board.missing_items;
    std::set<std::string> in_report;
    for (const Item* it : scored) in_report.insert(it->id());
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
    if (!sampled) {
      r.methods.push_back(std::move(mr));
      continue;
    }
    // The mean over samples, with two-level intervals; then its majority and best rows.
    std::vector<MethodReport> reduced = sampled_reports(mr, *sampled, options.bootstrap);
    r.methods.insert(r.methods.end(), std::make_move_iterator(reduced.begin()),
                     std::make_move_iterator(reduced.end()));
  }
  for (std::size_t a = 0; a < r.methods.size(); ++a)
    for (std::size_t b = a + 1; b < r.methods.size(); ++b) {
      // The items both have, in report order; an item missing from either is never paired.
      std::map<std::string, const ItemScore*> of_b;
      for (const auto& s : r.methods[b].board.items)
        if (!s.missing) of_b[s.item] = &s;
      std::vector<ItemScore> common_a, common_b;
      for (const auto& s : r.methods[a].board.items)
        if (auto it = of_b.find(s.item); !s.missing && it != of_b.end()) {
          common_a.push_back(s);
          common_b.push_back(*it->second);
        }
      for (Metric m : all_metrics()) {
        if (!m.spec().paired) continue;
        PairedTest t;
        if (!common_a.empty())
          t = paired_test(paired_values(r.methods[a], common_a, m),
                          paired_values(r.methods[b], common_b, m), options.bootstrap);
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
    }
  r.tables = report_tables(r);
  return r;
}

json report_json(const Report& r) {
  json j = {{"format_version", kReportFormatVersion},
            {"title", r.title},
            {"item_set", item_set_name(r.item_set)},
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
    m["source"] = mr.source;
    m["floor"] = mr.floor;
    m["failed_items"] = mr.failed_items;
    m["paper_key"] = mr.paper_key;
    if (mr.samples > 1) {  // run --samples: the mean over samples, two-level intervals
      m["samples"] = mr.samples;
      m["within_item_sd_f1"] = mr.within_item_sd_f1;
    }
    if (!mr.sample_reducer.empty()) m["sample_reducer"] = mr.sample_reducer;
    for (Metric k : all_metrics()) m["intervals"][metric_key(k)] = interval_json(mr.overall.at(k));
    for (const auto& [g, i] : mr.f1_by_bucket) m["f1_intervals_by_parts"][g] = interval_json(i);
    for (const auto& [g, i] : mr.f1_by_category)
      m["f1_intervals_by_category"][g] = interval_json(i);
    j["methods"].push_back(m);
  }
  for (const auto& p : r.paired)  // an untested pair (no common item) has nulls
    j["paired"].push_back({{"a", p.a},
                           {"b", p.b},
                           {"metric", metric_key(p.metric)},
                           {"items", p.items},
                           {"mean_a", p.tested() ? json(p.mean_a) : json()},
                           {"mean_b", p.tested() ? json(p.mean_b) : json()},
                           {"difference", p.tested() ? interval_json(p.difference) : json()},
                           {"p_value", p.tested() ? json(p.p_value) : json()}});
  j["tables"] = json::parse(render_tables(r.tables, TableFormat::kJson))["tables"];
  j["paper"] = r.paper;
  if (!r.trees.is_null()) j["trees"] = r.trees;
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
    if (r.item_set == ItemSet::kUnion)
      line("main_results", m, "missing", mr.missing_items.size(), std::nullopt);
    line("error_analysis", m, "tp", mr.board.overall.tp, std::nullopt);
    line("error_analysis", m, "fp", mr.board.overall.fp, std::nullopt);
    line("error_analysis", m, "fn", mr.board.overall.fn, std::nullopt);
    for (const auto& [g, i] : mr.f1_by_bucket) line("by_parts", m, g + " f1", i.estimate, i);
    for (const auto& [g, i] : mr.f1_by_category) line("by_category", m, g + " f1", i.estimate, i);
  }
  for (const auto& p : r.paired) {
    std::string row = p.a + " vs " + p.b;
    line("paired_tests", row, metric_key(p.metric) + " items", p.items, std::nullopt);
    if (!p.tested()) continue;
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
        ". Floors: " + (floors.empty() ? "none" : floors) + ".\n\n" + item_set_note(r) +
        " Paired tests compare two methods on the items both have.\n\n";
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
