rar_test(parse_test SOURCES parse_test.cpp DEPS rar_parse)
