find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
# Debian 12 ships OpenCV's headers and libraries without its CMake package files.
find_path(RAR_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
find_library(RAR_OPENCV_CORE opencv_core REQUIRED)
find_library(RAR_OPENCV_IMGPROC opencv_imgproc REQUIRED)
find_library(RAR_OPENCV_IMGCODECS opencv_imgcodecs REQUIRED)

rar_stage(vlm SOURCES client.cpp http.cpp cache.cpp images.cpp
          DEPS rar_common CURL::libcurl SQLite::SQLite3 OpenSSL::Crypto nlohmann_json::nlohmann_json
               spdlog::spdlog Threads::Threads
               ${RAR_OPENCV_IMGCODECS} ${RAR_OPENCV_IMGPROC} ${RAR_OPENCV_CORE})
target_include_directories(rar_vlm SYSTEM PRIVATE ${RAR_OPENCV_INCLUDE})
