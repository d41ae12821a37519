find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)

rar_stage(vlm SOURCES client.cpp http.cpp cache.cpp images.cpp
          DEPS rar_common CURL::libcurl SQLite::SQLite3 OpenSSL::Crypto nlohmann_json::nlohmann_json
               spdlog::spdlog Threads::Threads)
# OpenCV stays private: only images.cpp includes it.
target_link_libraries(rar_vlm PRIVATE rar_opencv_imgcodecs rar_opencv_imgproc rar_opencv_core)
