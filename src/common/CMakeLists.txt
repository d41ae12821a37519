find_package(OpenSSL REQUIRED)
rar_stage(common SOURCES util.cpp template.cpp plugin.cpp file_hashes.cpp dir_lock.cpp progress.cpp
                 log.cpp
          PUBLIC nlohmann_json::nlohmann_json fmt::fmt
          PRIVATE Threads::Threads fmt::fmt spdlog::spdlog ${CMAKE_DL_LIBS})
# OpenSSL's libcrypto, loaded by the first hash (src/common/crypto_plugin.hpp).
rar_plugin(crypto SOURCES crypto_openssl.cpp PRIVATE OpenSSL::Crypto)
# The last place default_prompts_dir() looks: the source tree this binary was built from.
target_compile_definitions(rar_common PRIVATE RAR_SOURCE_PROMPTS_DIR="${PROJECT_SOURCE_DIR}/prompts")
target_compile_definitions(rar_common PRIVATE RAR_PLUGIN_BUILD_DIR="${CMAKE_BINARY_DIR}")
