# config: the TOML run config reader (toml++, header-only). Small on purpose: the fuzz build
# (tests/fuzz/fuzz_config.cpp) links only this and what it needs.
rar_stage(config SOURCES config_file.cpp PRIVATE rar_dataset rar_common fmt::fmt)
