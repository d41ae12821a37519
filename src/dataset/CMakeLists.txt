rar_stage(dataset SOURCES dataset.cpp DEPS nlohmann_json::nlohmann_json fmt::fmt)
