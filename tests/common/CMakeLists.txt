rar_test(common_test NO_CLI SOURCES durable_log_test.cpp template_test.cpp DEPS rar_common)
