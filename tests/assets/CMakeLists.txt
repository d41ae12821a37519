rar_test(assets_test
         SOURCES test_pages.cpp test_overview.cpp test_offscreen.cpp test_prepare_cli.cpp
         DEPS rar_assets rar_dataset rar_opencv_core rar_opencv_imgproc rar_opencv_imgcodecs
              PkgConfig::OSMESA nlohmann_json::nlohmann_json)
