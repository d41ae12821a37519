rar_test(test_geometric SOURCES test_geometric.cpp DEPS rar_predictors rar_mesh rar_dataset)
rar_test(test_shape_prior SOURCES test_shape_prior.cpp DEPS rar_predictors rar_mesh rar_dataset)
# fmt: rar_dataset uses it without declaring it (see report to the integrator).
rar_test(test_predictors_cli SOURCES test_predictors_cli.cpp DEPS rar_dataset fmt::fmt
         nlohmann_json::nlohmann_json)
rar_test(test_predictors_real SOURCES test_predictors_real.cpp DEPS rar_predictors rar_metrics
         rar_dataset)
# Real-data distances and features are cached under the build tree (keyed by mesh content).
target_compile_definitions(test_predictors_real
                           PRIVATE RAR_TEST_WORK_DIR="${CMAKE_CURRENT_BINARY_DIR}/work")
