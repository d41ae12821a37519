rar_test(report_stats_test SOURCES bootstrap_test.cpp DEPS rar_report)
rar_test(report_samples_test SOURCES samples_test.cpp DEPS rar_report)
rar_test(report_test SOURCES report_test.cpp DEPS rar_report rar_predictors rar_image fmt::fmt)
rar_test(report_cli_test SOURCES report_cli_test.cpp DEPS rar_report nlohmann_json::nlohmann_json)
