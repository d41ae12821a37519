# rar-eval run against a real llama.cpp llama-server (tools/build-llama-server.sh) serving
# a tiny random-weight vision model that the tests write (make_tiny_vlm.py). Each test
# starts and stops its own server on 127.0.0.1 (llama-server-ctl.sh), so tests can run in
# parallel; in CI a missing llama-server is a failure, elsewhere a skip.
rar_test(llama_server_test SOURCES llama_server_test.cpp
         DEPS nlohmann_json::nlohmann_json fmt::fmt rar_common rar_methods rar_sim)
target_compile_definitions(llama_server_test PRIVATE
                           RAR_TEST_WORK_DIR="${CMAKE_BINARY_DIR}/test-work")
