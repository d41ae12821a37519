rar_test(test_geometric SOURCES test_geometric.cpp DEPS rar_predictors rar_mesh rar_dataset)
rar_test(test_shape_prior SOURCES test_shape_prior.cpp DEPS rar_predictors rar_mesh rar_dataset)
