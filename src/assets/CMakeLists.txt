# assets: manual pages (poppler-cpp), parts overviews (assimp via rar_mesh, OSMesa, OpenCV).
pkg_check_modules(POPPLER_CPP REQUIRED IMPORTED_TARGET poppler-cpp)
rar_stage(assets SOURCES pages.cpp offscreen_context.cpp overview.cpp
          PUBLIC rar_dataset
          PRIVATE rar_common rar_mesh rar_opencv_core rar_opencv_imgproc rar_opencv_imgcodecs
                  PkgConfig::POPPLER_CPP PkgConfig::OSMESA nlohmann_json::nlohmann_json
                  spdlog::spdlog)
