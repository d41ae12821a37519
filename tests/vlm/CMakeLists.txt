rar_test(vlm_client_test NO_CLI SOURCES client_test.cpp PLUGINS rar_http
         DEPS rar_vlm fake_vlm rar_image)
