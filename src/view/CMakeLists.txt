# The static sample viewer (rar-eval view). rar_report for the run pages' tables, intervals,
# paired tests and plots; rar_runner for the work-dir index; rar_image (libpng/libjpeg) for
# the thumbnails; rar_sim for the episode logs an item page shows.
rar_stage(view SOURCES site.cpp site_parts.cpp item_page.cpp run_page.cpp compare_page.cpp
                       templates.cpp thumbnails.cpp tree_view.cpp
          PUBLIC rar_dataset rar_metrics nlohmann_json::nlohmann_json
          PRIVATE rar_report rar_tree rar_runner rar_assets rar_sim rar_image rar_common fmt::fmt spdlog::spdlog)
# The last place default_templates_dir() looks: the source tree this binary was built from.
target_compile_definitions(rar_view PRIVATE
  RAR_SOURCE_VIEW_TEMPLATES_DIR="${PROJECT_SOURCE_DIR}/templates/view")
