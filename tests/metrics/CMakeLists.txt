rar_test(metrics_test SOURCES metrics_test.cpp DEPS rar_metrics rar_predictors rar_report)
