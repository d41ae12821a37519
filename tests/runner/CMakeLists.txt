rar_test(runner_test SOURCES runner_test.cpp DEPS rar_runner rar_assets rar_dataset fake_vlm)
