rar_stage(parse SOURCES parse.cpp DEPS rar_metrics nlohmann_json::nlohmann_json)
