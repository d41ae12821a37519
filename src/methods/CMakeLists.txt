rar_stage(methods SOURCES methods.cpp ask.cpp PUBLIC rar_dataset rar_metrics rar_vlm PRIVATE rar_common)
