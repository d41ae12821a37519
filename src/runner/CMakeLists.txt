set(RAR_RUNNER_DEPS rar_methods rar_parse rar_vlm rar_metrics rar_report rar_predictors
    rar_assets rar_dataset rar_common nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt)
# The retrieval stage (BM25, FAISS) joins when it is built; without it cover-page and
# full-manual use the target's own manual and rag-images is skipped with that reason.
if(TARGET rar_retrieval)
  list(APPEND RAR_RUNNER_DEPS rar_retrieval)
endif()
rar_stage(runner SOURCES runner.cpp materials.cpp DEPS ${RAR_RUNNER_DEPS})
if(TARGET rar_retrieval)
  target_compile_definitions(rar_runner PRIVATE RAR_HAVE_RETRIEVAL=1)
endif()
