rar_test(sim_physics_test SOURCES sim_physics_test.cpp DEPS rar_sim)
