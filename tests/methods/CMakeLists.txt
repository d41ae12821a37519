rar_test(methods_test NO_CLI SOURCES methods_test.cpp tree_task_test.cpp
         DEPS rar_methods rar_runner rar_tree rar_dataset
         PLUGINS rar_pdf rar_render rar_mesh_io rar_faiss)
target_compile_definitions(methods_test PRIVATE RAR_TEST_WORK_DIR="${CMAKE_BINARY_DIR}/test-work")
