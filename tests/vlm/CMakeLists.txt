add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../fake_vlm_server
                 ${CMAKE_CURRENT_BINARY_DIR}/fake_vlm_server)
rar_test(vlm_client_test SOURCES client_test.cpp
         DEPS rar_vlm fake_vlm ${RAR_OPENCV_IMGCODECS} ${RAR_OPENCV_IMGPROC} ${RAR_OPENCV_CORE})
target_include_directories(vlm_client_test SYSTEM PRIVATE ${RAR_OPENCV_INCLUDE})
