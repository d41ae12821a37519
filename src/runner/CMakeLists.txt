rar_stage(runner SOURCES runner.cpp
          DEPS rar_methods rar_parse rar_vlm rar_metrics rar_report rar_predictors rar_dataset
               rar_common nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt)
