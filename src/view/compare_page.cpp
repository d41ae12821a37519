// The comparison page of two configs (of one run, or the same config of two runs).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <set>
#include <system_error>

#include "rar/util.hpp"
#include "view/site_context.hpp"

namespace rar::view::detail {

// A comparison page of two configs (of one run, or the same config of two runs) on the
// items both have.
std::string compare_page(const SiteContext& c, const RunInput& run, const Side& a, const Side& b) {
  json rows = json::array();
  std::vector<std::pair<double, json>> sorted;
  for (const auto& [id, pa] : a.run->predictions) {
    auto pb = b.run->predictions.find(id);
    if (pb == b.run->predictions.end()) continue;
    const Item* item = c.dataset.find(id);
    if (!item) continue;
    const ItemScore sa = score_item(*item, pa.edges), sb = score_item(*item, pb->second.edges);
    const EdgeSet tp_a = intersect(pa.edges, item->connections);
    const EdgeSet tp_b = intersect(pb->second.edges, item->connections);
    auto status = [&](const Side& side) {
      const ResultLine* l = side.results->find(side.run->config, id);
      return l ? std::string(to_string(l->status)) : std::string("floor");
    };
    auto href = [&](const Side& side) {
      return side.results->find(side.run->config, id)
                 ? json(side.items_href + item_page_name(side.run->config, id))
                 : json(false);
    };
    json row{{"item", id},
             {"parts", item->parts_ct},
             {"f1_a", num(sa.f1)},
             {"f1_b", num(sb.f1)},
             {"diff", fmt::format("{:+.3f}", sa.f1 - sb.f1)},
             {"only_a", edges_text(minus(tp_a, tp_b))},
             {"only_b", edges_text(minus(tp_b, tp_a))},
             {"status_a", status(a)},
             {"status_b", status(b)},
             {"href_a", href(a)},
             {"href_b", href(b)}};
    sorted.emplace_back(-(sa.f1 - sb.f1), std::move(row));
  }
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const auto& x, const auto& y) { return x.first < y.first; });
  for (auto& [_, row] : sorted) rows.push_back(std::move(row));
  json m{{"title", a.label + " vs " + b.label},
         {"crumbs",
          json::array({crumb("../../../index.html", "runs"), crumb("../index.html", run.id)})},
         {"a", a.label},
         {"b", b.label},
         {"rows", rows}};
  return c.templates.render("compare", m);
}

}  // namespace rar::view::detail
