rar_stage(runner SOURCES runner.cpp materials.cpp preflight.cpp solvers.cpp tables.cpp progress.cpp
          benchmark.cpp run_settings.cpp batch.cpp estimate.cpp
          PUBLIC rar_dataset rar_methods rar_metrics rar_predictors rar_vlm rar_config
                 nlohmann_json::nlohmann_json
          PRIVATE rar_parse rar_report rar_tree rar_assets rar_retrieval rar_common spdlog::spdlog fmt::fmt)
