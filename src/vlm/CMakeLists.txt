find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)

# libcurl (http.cpp), SQLite (cache.cpp), OpenSSL (content digests) and OpenCV (images.cpp)
# are private; vlm.hpp includes only nlohmann/json.
rar_stage(vlm SOURCES client.cpp http.cpp cache.cpp images.cpp
          PUBLIC nlohmann_json::nlohmann_json
          PRIVATE rar_common CURL::libcurl SQLite::SQLite3 OpenSSL::Crypto spdlog::spdlog
                  Threads::Threads rar_opencv_imgcodecs rar_opencv_imgproc rar_opencv_core)
