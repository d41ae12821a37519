file(GLOB RAR_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(rar-eval ${RAR_CLI_SOURCES})
target_include_directories(rar-eval PRIVATE ${PROJECT_SOURCE_DIR}/src)
# Every stage; a subcommand file uses only the stages it needs.
list(TRANSFORM RAR_STAGES PREPEND rar_ OUTPUT_VARIABLE RAR_STAGE_TARGETS)
target_link_libraries(rar-eval PRIVATE ${RAR_STAGE_TARGETS} CLI11::CLI11 spdlog::spdlog fmt::fmt
                      nlohmann_json::nlohmann_json)
target_compile_options(rar-eval PRIVATE -Wall -Wextra)
set_target_properties(rar-eval PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(rar-eval PRIVATE RAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
