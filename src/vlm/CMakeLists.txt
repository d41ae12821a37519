find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
# Debian ships OpenCV's per-module -dev packages without OpenCVConfig.cmake, so the modules
# are found directly (same imported targets as the assets stage; the first stage defines them).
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

rar_stage(vlm SOURCES client.cpp http.cpp cache.cpp images.cpp
          DEPS rar_common CURL::libcurl SQLite::SQLite3 OpenSSL::Crypto nlohmann_json::nlohmann_json
               spdlog::spdlog Threads::Threads)
# OpenCV stays private: only images.cpp includes it.
target_link_libraries(rar_vlm PRIVATE rar_opencv_imgcodecs rar_opencv_imgproc rar_opencv_core)
