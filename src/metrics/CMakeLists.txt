rar_stage(metrics SOURCES metrics.cpp results.cpp DEPS rar_dataset nlohmann_json::nlohmann_json fmt::fmt spdlog::spdlog)
