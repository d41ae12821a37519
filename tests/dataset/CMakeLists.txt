rar_test(dataset_test SOURCES dataset_test.cpp DEPS rar_dataset rar_mesh)
