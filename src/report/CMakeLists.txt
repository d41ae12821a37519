find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
file(GLOB RAR_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
rar_stage(report SOURCES ${RAR_REPORT_SOURCES}
          DEPS rar_metrics rar_dataset rar_predictors rar_common nlohmann_json::nlohmann_json fmt::fmt
               spdlog::spdlog)
# cairo is private: only plots.cpp includes it.
target_link_libraries(rar_report PRIVATE PkgConfig::CAIRO)
