rar_stage(methods SOURCES methods.cpp PUBLIC rar_dataset rar_vlm PRIVATE rar_common)
