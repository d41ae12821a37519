# assets: manual pages (poppler-cpp), parts overviews (assimp via rar_mesh, OSMesa, OpenCV).
find_package(PkgConfig REQUIRED)
pkg_check_modules(POPPLER_CPP REQUIRED IMPORTED_TARGET poppler-cpp)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)


set(RAR_ASSETS_DEPS rar_common rar_opencv_core rar_opencv_imgproc rar_opencv_imgcodecs
    PkgConfig::POPPLER_CPP PkgConfig::OSMESA)
foreach(stage dataset mesh)
  if(TARGET rar_${stage})
    list(APPEND RAR_ASSETS_DEPS rar_${stage})
  endif()
endforeach()
rar_stage(assets SOURCES pages.cpp offscreen_context.cpp overview.cpp DEPS ${RAR_ASSETS_DEPS})
target_link_libraries(rar_assets PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog)
