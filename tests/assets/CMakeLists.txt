# test_offscreen drives the OSMesa context of librar_render.so directly, so its source is
# compiled in with OSMesa, OpenCV and the image stage; the other suites go through the stage and its plugins
# (built by rar-main, which every suite that runs the CLI depends on).
rar_test(assets_test
         SOURCES test_pages.cpp test_overview.cpp test_offscreen.cpp test_prepare_cli.cpp
                 test_plugins_missing.cpp ${PROJECT_SOURCE_DIR}/src/assets/offscreen_context.cpp
         DEPS rar_assets rar_dataset rar_image rar_opencv_core rar_opencv_imgproc
              PkgConfig::OSMESA nlohmann_json::nlohmann_json)
