file(GLOB RAR_PREDICTOR_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
rar_stage(predictors SOURCES ${RAR_PREDICTOR_SOURCES}
          DEPS rar_dataset rar_mesh rar_metrics rar_common nlohmann_json::nlohmann_json
               spdlog::spdlog)
# Bullet (collision queries of the geometric predictor) stays private: only
# surface_distance.cpp includes it.
find_package(PkgConfig REQUIRED)
pkg_check_modules(BULLET REQUIRED IMPORTED_TARGET bullet)
target_link_libraries(rar_predictors PRIVATE PkgConfig::BULLET)
