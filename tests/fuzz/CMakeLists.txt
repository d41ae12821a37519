# libFuzzer targets (clang only): configure a separate build with
#   CC=clang CXX=clang++ cmake -S . -B build-fuzz -G Ninja -DRAR_FUZZ=ON
# tools/fuzz.sh does that and runs each target for a bounded time.
function(rar_fuzzer name)
  cmake_parse_arguments(F "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${F_SOURCES})
  target_link_libraries(${name} PRIVATE ${F_DEPS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()

rar_fuzzer(fuzz_dataset SOURCES fuzz_dataset.cpp DEPS rar_dataset)
rar_fuzzer(fuzz_predictions SOURCES fuzz_predictions.cpp DEPS rar_metrics spdlog::spdlog)
rar_fuzzer(fuzz_parse SOURCES fuzz_parse.cpp DEPS rar_parse)
rar_fuzzer(fuzz_config SOURCES fuzz_config.cpp DEPS rar_config)
