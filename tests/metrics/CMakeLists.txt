rar_test(metrics_test NO_CLI SOURCES metrics_test.cpp DEPS rar_metrics rar_predictors rar_report rar_common
         spdlog::spdlog)
