file(GLOB RAR_REPORT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
rar_stage(report SOURCES ${RAR_REPORT_SOURCES} DEPS rar_metrics rar_dataset nlohmann_json::nlohmann_json fmt::fmt)
