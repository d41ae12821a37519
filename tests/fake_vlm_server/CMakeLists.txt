# The fake OpenAI-compatible server (the only test double of the project): a library for
# in-process tests and an executable for tools/bench-runner.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CPP_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(OpenSSL REQUIRED)

add_library(fake_vlm STATIC fake_vlm_server.cpp)
target_include_directories(fake_vlm PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fake_vlm PUBLIC nlohmann_json::nlohmann_json Threads::Threads
                      PRIVATE PkgConfig::CPP_HTTPLIB OpenSSL::SSL OpenSSL::Crypto rar_image)

add_executable(fake-vlm-server main.cpp)
target_link_libraries(fake-vlm-server PRIVATE fake_vlm)
