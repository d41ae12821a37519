# sim: Bullet physics (pkg-config bullet); screenshots through the assets stage's OSMesa
# context, with OpenCV for textures and labels; the closed loop through the vlm client
# (public: VlmChooser takes a rar::VlmClient).
rar_stage(sim SOURCES world.cpp controller.cpp episode.cpp log.cpp render.cpp closed_loop.cpp
          PUBLIC rar_dataset rar_vlm
          PRIVATE rar_common rar_metrics rar_parse rar_assets rar_opencv_core rar_opencv_imgproc
                  rar_opencv_imgcodecs PkgConfig::BULLET PkgConfig::OSMESA
                  nlohmann_json::nlohmann_json fmt::fmt)
