rar_test(tree_test NO_CLI SOURCES tree_test.cpp equivalence_test.cpp
         DEPS rar_tree rar_dataset rar_common spdlog::spdlog PLUGINS rar_mesh_io)
rar_test(tree_cli_test SOURCES tree_cli_test.cpp DEPS rar_dataset nlohmann_json::nlohmann_json)
