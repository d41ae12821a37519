find_package(CURL REQUIRED)
find_package(SQLite3 REQUIRED)

# SQLite (cache.cpp) and the image stage (images.cpp) are private (digests and base64 go
# through rar_common's librar_crypto.so);
# vlm.hpp includes only nlohmann/json. libcurl is in the plugin librar_http.so
# (http_curl.cpp), which http.cpp loads on the first request (http_plugin.hpp).
rar_stage(vlm SOURCES client.cpp http.cpp cache.cpp images.cpp
          PUBLIC nlohmann_json::nlohmann_json
          PRIVATE rar_common SQLite::SQLite3 spdlog::spdlog
                  Threads::Threads rar_image)
rar_plugin(http SOURCES http_curl.cpp PRIVATE CURL::libcurl)
