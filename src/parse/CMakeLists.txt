rar_stage(parse SOURCES parse.cpp PUBLIC rar_metrics PRIVATE nlohmann_json::nlohmann_json)
