file(GLOB RAR_PREDICTOR_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
# Bullet: the collision queries of the geometric predictor (surface_distance.cpp).
rar_stage(predictors SOURCES ${RAR_PREDICTOR_SOURCES}
          PUBLIC rar_dataset rar_metrics
          PRIVATE rar_mesh rar_common PkgConfig::BULLET nlohmann_json::nlohmann_json spdlog::spdlog)
