file(GLOB RAR_PREDICTOR_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
# Bullet: the collision queries of the geometric predictor (surface_distance.cpp).
rar_stage(predictors SOURCES ${RAR_PREDICTOR_SOURCES}
          PUBLIC rar_dataset rar_metrics
          PRIVATE rar_mesh rar_common PkgConfig::BULLET nlohmann_json::nlohmann_json spdlog::spdlog)

# The work dir's caches of mesh distances (<work>/contacts/) and shape features
# (<work>/shapes/) are keyed by what computes them, not by a version someone must remember to
# bump: a SHA-256 of the sources of the algorithm and of the mesh loader, with the versions of
# Bullet and assimp, taken at configure time. Editing one of those files re-runs CMake
# (CMAKE_CONFIGURE_DEPENDS), so a changed algorithm gets new keys and never a stale cache.
find_package(assimp QUIET)
function(rar_code_digest out)
  set(text "")
  foreach(f ${ARGN})
    file(SHA256 ${f} h)
    file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR} ${f})
    string(APPEND text "${rel} ${h}\n")
  endforeach()
  string(SHA256 digest "${text}")
  set(${out} ${digest} PARENT_SCOPE)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${ARGN})
endfunction()
set(mesh_code ${PROJECT_SOURCE_DIR}/include/rar/mesh.hpp ${PROJECT_SOURCE_DIR}/src/mesh/mesh.cpp
              ${PROJECT_SOURCE_DIR}/src/mesh/assimp_mesh.cpp
              ${PROJECT_SOURCE_DIR}/src/mesh/mesh_plugin.hpp)
rar_code_digest(contacts_digest ${CMAKE_CURRENT_SOURCE_DIR}/geometric.cpp
                ${CMAKE_CURRENT_SOURCE_DIR}/surface_distance.cpp
                ${CMAKE_CURRENT_SOURCE_DIR}/surface_distance.hpp ${mesh_code})
rar_code_digest(shapes_digest ${CMAKE_CURRENT_SOURCE_DIR}/shape_prior_features.cpp
                ${CMAKE_CURRENT_SOURCE_DIR}/shape_prior.hpp ${mesh_code})
set(libs "bullet ${BULLET_VERSION} assimp ${assimp_VERSION}")
target_compile_definitions(rar_predictors PRIVATE
                           RAR_CONTACTS_CODE="${contacts_digest} ${libs}"
                           RAR_SHAPES_CODE="${shapes_digest} ${libs}")
