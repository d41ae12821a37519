rar_stage(methods SOURCES methods.cpp DEPS rar_vlm rar_dataset rar_common nlohmann_json::nlohmann_json)
