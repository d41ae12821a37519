#!/usr/bin/env bash
# The test command of the README: installs the test command's packages on top of the main
# job's (tools/install-deps.sh --test), sets up the main job with CLIP (tools/setup.sh
# --with-clip: data, the binary and its plugins), turns the suites on in build/ and builds
# them, checks the compile time of each file of rar-main (tools/check-tu-times), runs the
# suites of the stages that parse untrusted input under AddressSanitizer +
# UndefinedBehaviorSanitizer, then the whole ctest suite. CI runs it with CI=true (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh --test
./tools/setup.sh --with-clip  # the suites cover CLIP (tiny random-weight models)
# setup configures build/ without the suites; turning them on adds targets and changes no
# flag of the stages, so what setup built is not rebuilt.
cmake -S . -B build -DRAR_BUILD_TESTS=ON >/dev/null
cmake --build build -j"$(nproc)"
# No file of rar-main over its compile budget (docs/PERFORMANCE.md, "Build").
tools/check-tu-times build
# The real OpenAI-compatible server of tests/llama (built once per machine into a cache).
RAR_LLAMA_SERVER=$(./tools/build-llama-server.sh)
export RAR_LLAMA_SERVER

# Sanitizer build: only the suites of the untrusted-input stages (dataset loader,
# predictions/results reader, model-output parser, HTTP client, config reader, durable
# results log, PNG/JPEG decoders, the viewer's escaping, tree files and tree answers), so
# that it fits CI's time on two cores. See docs/RELIABILITY.md.
SANITIZED_SUITES=(dataset_test metrics_test parse_test vlm_client_test config_test common_test
                  image_test view_test tree_test)
if [ ! -f build-asan/build.ninja ]; then
  launcher=()
  command -v ccache >/dev/null && launcher=(-DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
  cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=Debug -DRAR_SANITIZE=address,undefined \
    "${launcher[@]}" >/dev/null
fi
cmake --build build-asan -j"$(nproc)" --target "${SANITIZED_SUITES[@]}"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in "${SANITIZED_SUITES[@]}"; do
  bin=$(find build-asan/tests -type f -name "$t" | head -n1)
  echo "sanitized: $t"
  "$bin" --gtest_brief=1
done
unset ASAN_OPTIONS UBSAN_OPTIONS

ctest --test-dir build --output-on-failure -j2
