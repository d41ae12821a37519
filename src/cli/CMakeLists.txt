file(GLOB RAR_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(rar-eval ${RAR_CLI_SOURCES})
target_include_directories(rar-eval PRIVATE ${PROJECT_SOURCE_DIR}/src)
# Every stage; a subcommand file uses only the stages it needs.
list(TRANSFORM RAR_STAGES PREPEND rar_ OUTPUT_VARIABLE RAR_STAGE_TARGETS)
target_link_libraries(rar-eval PRIVATE ${RAR_STAGE_TARGETS} CLI11::CLI11 spdlog::spdlog fmt::fmt
                      nlohmann_json::nlohmann_json)
# -O1: the commands only parse flags and call the stages, and CLI11's header-only templates
# are most of what their files compile (-O1 takes about a fifth less CPU than -O2 here;
# docs/PERFORMANCE.md, "Build").
target_compile_options(rar-eval PRIVATE -Wall -Wextra $<$<CONFIG:RelWithDebInfo,Release>:-O1>)
set_target_properties(rar-eval PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(rar-eval PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# CLI11 is parsed by every command file: precompiled once for this target, with the headers
# the stages' header share (its flags differ from rar_pch's: RAR_SOURCE_DIR, no -Wno-...).
if(RAR_PCH)
  target_precompile_headers(rar-eval PRIVATE <CLI/CLI.hpp> ${RAR_PCH_HEADERS})
endif()
