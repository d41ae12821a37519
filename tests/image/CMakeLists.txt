# The image stage's suite. The CMYK JPEGs are written through libjpeg here; OpenCV, where
# the build still has it, is the reference for resize_area's INTER_AREA equivalence.
find_package(JPEG REQUIRED)
rar_test(image_test NO_CLI SOURCES image_test.cpp DEPS rar_image rar_common JPEG::JPEG)
if(TARGET rar_opencv_imgproc AND TARGET rar_opencv_core)
  target_link_libraries(image_test PRIVATE rar_opencv_imgproc rar_opencv_core)
  target_compile_definitions(image_test PRIVATE RAR_IMAGE_TEST_OPENCV)
endif()
