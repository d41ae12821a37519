rar_test(common_test NO_CLI SOURCES durable_log_test.cpp template_test.cpp plugin_test.cpp
                                      dir_lock_test.cpp
         DEPS rar_common)

# A plugin built like rar_plugin()'s, for the loader's tests (not installed).
add_library(rar_test_plugin MODULE test_plugin.cpp)
target_include_directories(rar_test_plugin PRIVATE ${PROJECT_SOURCE_DIR}/include)
target_compile_options(rar_test_plugin PRIVATE -fvisibility=hidden)
add_dependencies(common_test rar_test_plugin)
target_compile_definitions(common_test PRIVATE
  RAR_TEST_PLUGIN_PATH="$<TARGET_FILE:rar_test_plugin>")
