pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
file(GLOB RAR_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM RAR_REPORT_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/plots_cairo.cpp)
# cairo is in the plugin librar_plot.so (plots_cairo.cpp), which plots.cpp loads when a
# report draws its plots (plots_plugin.hpp). rar_predictors for the floors a report prints
# (runs.cpp); its Bullet is private to it and reaches a binary's link only as the library
# it is.
rar_stage(report SOURCES ${RAR_REPORT_SOURCES}
          PUBLIC rar_dataset rar_metrics rar_predictors nlohmann_json::nlohmann_json
          PRIVATE rar_common fmt::fmt spdlog::spdlog)
rar_plugin(plot SOURCES plots_cairo.cpp
           PRIVATE PkgConfig::CAIRO fmt::fmt nlohmann_json::nlohmann_json)
target_compile_definitions(rar_report PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
