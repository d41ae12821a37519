find_package(GTest REQUIRED)
include(GoogleTest)

# rar_test(NAME [NO_CLI] SOURCES ... DEPS ... PLUGINS ...): one GoogleTest executable
# registered with ctest. PLUGINS names the plugin targets (rar_http, ...) a NO_CLI suite's
# stages load at run time; a suite that runs the CLI is built after rar-main, every plugin. Tests find the CLI through RAR_EVAL_BIN and the project through RAR_SOURCE_DIR;
# the binary is built first unless NO_CLI says the suite never runs it (so that the
# sanitizer build of tools/test.sh can build a suite alone).
function(rar_test name)
  cmake_parse_arguments(T "NO_CLI" "" "SOURCES;DEPS;PLUGINS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(${name} PRIVATE ${T_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             RAR_EVAL_BIN="$<TARGET_FILE:rar-eval>")
  if(NOT T_NO_CLI)
    add_dependencies(${name} rar-main)
  endif()
  # Every stage hashes through librar_crypto.so (rar::sha256_hex), so every suite needs it.
  add_dependencies(${name} rar_crypto ${T_PLUGINS})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
endfunction()

# The fake OpenAI-compatible server, used by the vlm, runner, sim and cli suites.
add_subdirectory(fake_vlm_server)

# Each stage keeps its suites in tests/<stage>/CMakeLists.txt (mesh is tested through
# dataset and predictors); cli and llama run the binary.
foreach(dir common image dataset config metrics assets retrieval vlm parse methods predictors report
            tree runner sim view cli llama browser slurm)
  add_subdirectory(${dir})
endforeach()
