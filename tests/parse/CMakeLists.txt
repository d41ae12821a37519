rar_test(parse_test NO_CLI SOURCES parse_test.cpp DEPS rar_parse)
