rar_test(cli_foundation_test SOURCES foundation_test.cpp DEPS nlohmann_json::nlohmann_json)
rar_test(cli_bad_inputs_test SOURCES bad_inputs_test.cpp DEPS nlohmann_json::nlohmann_json rar_dataset
         fake_vlm)
rar_test(cli_openapi_test SOURCES openapi_test.cpp DEPS nlohmann_json::nlohmann_json rar_methods
         fake_vlm)
rar_test(cli_batch_test SOURCES batch_test.cpp DEPS nlohmann_json::nlohmann_json rar_dataset fake_vlm)
