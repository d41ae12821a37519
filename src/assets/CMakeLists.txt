# assets: manual pages (poppler-cpp), parts overviews (assimp via rar_mesh, OSMesa, OpenCV).
find_package(PkgConfig REQUIRED)
pkg_check_modules(POPPLER_CPP REQUIRED IMPORTED_TARGET poppler-cpp)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)

# Debian ships OpenCV's per-module -dev packages without OpenCVConfig.cmake or a .pc file
# unless the libopencv-dev meta package is installed, so the three modules are found directly.
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
foreach(module core imgproc imgcodecs)
  find_library(OPENCV_${module}_LIBRARY opencv_${module} REQUIRED)
  if(NOT TARGET rar_opencv_${module})
    add_library(rar_opencv_${module} UNKNOWN IMPORTED GLOBAL)
    set_target_properties(rar_opencv_${module} PROPERTIES
      IMPORTED_LOCATION ${OPENCV_${module}_LIBRARY}
      INTERFACE_INCLUDE_DIRECTORIES ${OPENCV_INCLUDE_DIR})
  endif()
endforeach()

set(RAR_ASSETS_DEPS rar_common rar_opencv_core rar_opencv_imgproc rar_opencv_imgcodecs
    PkgConfig::POPPLER_CPP PkgConfig::OSMESA)
foreach(stage dataset mesh)
  if(TARGET rar_${stage})
    list(APPEND RAR_ASSETS_DEPS rar_${stage})
  endif()
endforeach()
rar_stage(assets SOURCES pages.cpp offscreen_context.cpp overview.cpp DEPS ${RAR_ASSETS_DEPS})
target_link_libraries(rar_assets PRIVATE nlohmann_json::nlohmann_json spdlog::spdlog)
