rar_test(sim_physics_test SOURCES sim_physics_test.cpp DEPS rar_sim)
rar_test(sim_episode_test SOURCES sim_episode_test.cpp DEPS rar_sim rar_dataset rar_common)
rar_test(sim_render_test SOURCES sim_render_test.cpp DEPS rar_sim rar_image rar_opencv_core)
rar_test(sim_closed_loop_test NO_CLI SOURCES sim_closed_loop_test.cpp DEPS rar_sim fake_vlm rar_vlm
         PLUGINS rar_render rar_pdf rar_mesh_io rar_http)
