rar_stage(methods SOURCES methods.cpp ask.cpp tasks.cpp PUBLIC rar_dataset rar_metrics rar_vlm
          PRIVATE rar_common rar_parse rar_tree)
