pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
file(GLOB RAR_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
# cairo: plots.cpp. rar_predictors for the floors a report prints (runs.cpp); its Bullet is
# private to it and reaches a binary's link only as the library it is.
rar_stage(report SOURCES ${RAR_REPORT_SOURCES}
          PUBLIC rar_dataset rar_metrics rar_predictors nlohmann_json::nlohmann_json
          PRIVATE rar_common PkgConfig::CAIRO fmt::fmt spdlog::spdlog)
