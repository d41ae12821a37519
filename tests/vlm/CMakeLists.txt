add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../fake_vlm_server
                 ${CMAKE_CURRENT_BINARY_DIR}/fake_vlm_server)
rar_test(vlm_client_test NO_CLI SOURCES client_test.cpp
         DEPS rar_vlm fake_vlm rar_opencv_imgcodecs rar_opencv_imgproc rar_opencv_core)
