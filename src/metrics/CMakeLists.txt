rar_stage(metrics SOURCES metrics.cpp results.cpp samples.cpp PUBLIC rar_dataset nlohmann_json::nlohmann_json
          PRIVATE rar_common fmt::fmt spdlog::spdlog)
