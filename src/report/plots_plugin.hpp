// The table of librar_plot.so, the plugin that holds cairo (plots_cairo.cpp): plots.cpp
// forwards write_plots to it, so that cairo and what it pulls in (pixman, fontconfig,
// freetype, X11/xcb) are mapped only by a command that draws plots (report), never by
// score or --version.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "rar/plugin.hpp"
#include "rar/report.hpp"

namespace rar::report_detail {

struct PlotPluginTable {
  static constexpr int kAbi = 1;  // bump when this struct or rar::Report change
  rar::plugin::PluginHeader header;
  // write_plots as report.hpp documents it; `part_buckets` is part_bucket_names() (the
  // dataset stage's, passed in so that the plugin links only cairo and fmt).
  std::vector<std::pair<std::string, std::string>> (*write_plots)(
      const Report& report, const std::vector<std::string>& part_buckets,
      const std::filesystem::path& dir);
};

inline constexpr const char* kPlotPluginFile = "librar_plot.so";
inline constexpr const char* kPlotPluginEntry = "rar_plot_plugin";

}  // namespace rar::report_detail
