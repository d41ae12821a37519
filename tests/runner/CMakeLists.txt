rar_test(runner_test SOURCES runner_test.cpp DEPS rar_runner rar_dataset fake_vlm)
target_compile_definitions(runner_test PRIVATE RAR_TEST_WORK_DIR="${CMAKE_BINARY_DIR}/test-work")
