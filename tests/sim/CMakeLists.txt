rar_test(sim_physics_test SOURCES sim_physics_test.cpp DEPS rar_sim)
rar_test(sim_episode_test SOURCES sim_episode_test.cpp DEPS rar_sim rar_dataset rar_common)
