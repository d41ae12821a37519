find_package(SQLite3 REQUIRED)  # tests/sqlite_fault.hpp injects cache write failures
rar_test(vlm_client_test NO_CLI SOURCES client_test.cpp PLUGINS rar_http
         DEPS rar_vlm fake_vlm rar_image SQLite::SQLite3 spdlog::spdlog)
