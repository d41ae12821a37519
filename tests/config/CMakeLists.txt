rar_test(config_test NO_CLI SOURCES config_test.cpp DEPS rar_config)
