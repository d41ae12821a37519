// write_plots forwards to librar_plot.so (plots_cairo.cpp), loaded when a report is
// written, so that commands that draw nothing never map cairo.
#include "rar/dataset.hpp"
#include "rar/report.hpp"
#include "report/plots_plugin.hpp"

namespace rar {

std::vector<std::pair<std::string, std::string>> write_plots(const Report& r,
                                                             const std::filesystem::path& dir) {
  const auto& plugin = rar::plugin::load<report_detail::PlotPluginTable>(
      report_detail::kPlotPluginFile, report_detail::kPlotPluginEntry,
      "drawing the report's PNG plots");
  return plugin.write_plots(r, part_bucket_names(), dir);
}

}  // namespace rar
