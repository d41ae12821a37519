rar_stage(methods SOURCES methods.cpp DEPS rar_vlm rar_dataset rar_common nlohmann_json::nlohmann_json)
target_compile_definitions(rar_methods PRIVATE RAR_DEFAULT_PROMPTS_DIR="${PROJECT_SOURCE_DIR}/prompts")
