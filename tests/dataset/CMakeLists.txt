rar_test(dataset_test NO_CLI SOURCES dataset_test.cpp DEPS rar_dataset rar_mesh PLUGINS rar_mesh_io)
rar_test(dataset_stats_test NO_CLI SOURCES dataset_stats_test.cpp
         DEPS rar_report rar_dataset nlohmann_json::nlohmann_json)
