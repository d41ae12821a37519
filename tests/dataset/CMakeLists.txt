rar_test(dataset_test NO_CLI SOURCES dataset_test.cpp DEPS rar_dataset rar_mesh)
