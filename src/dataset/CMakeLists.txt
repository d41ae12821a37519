rar_stage(dataset SOURCES dataset.cpp PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
