# sim: Bullet physics (pkg-config bullet); the closed loop through the vlm client (public:
# VlmChooser takes a rar::VlmClient). Screenshots: render.cpp turns a World into a SceneView
# that scene_draw.cpp draws with OSMesa and OpenCV inside librar_render.so (declared in
# src/assets/CMakeLists.txt, with the overview drawing), so the stage links neither.
rar_stage(sim SOURCES world.cpp controller.cpp episode.cpp log.cpp render.cpp part_colour.cpp
                      closed_loop.cpp tree_plan.cpp
          PUBLIC rar_dataset rar_vlm
          PRIVATE rar_tree rar_common rar_metrics rar_methods rar_parse rar_assets PkgConfig::BULLET
                  nlohmann_json::nlohmann_json fmt::fmt)
