rar_test(cli_foundation_test SOURCES foundation_test.cpp DEPS nlohmann_json::nlohmann_json)
