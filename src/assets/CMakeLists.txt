# assets: manual pages and parts overviews. The stage keeps the caches, the job lists and
# the worker pools; the libraries that do the work are in plugins, loaded only when a page
# or an overview is not in the work dir (docs/ASSETS.md):
#   librar_pdf.so     poppler-cpp (pdf_poppler.cpp); the image stage encodes the pages
#   librar_render.so  OSMesa and OpenCV: the overview drawing (overview_draw.cpp and its
#                     OffscreenContext) and the simulator's frames (src/sim/scene_draw.cpp,
#                     built here because the plugin is one library for both stages)
# The meshes an overview draws are read by rar_mesh, whose assimp is in librar_mesh_io.so.
rar_stage(assets SOURCES pages.cpp overview.cpp work_index.cpp prepare.cpp
          PUBLIC rar_dataset
          PRIVATE rar_common rar_mesh rar_image nlohmann_json::nlohmann_json fmt::fmt spdlog::spdlog)

pkg_check_modules(POPPLER_CPP REQUIRED IMPORTED_TARGET poppler-cpp)
rar_plugin(pdf SOURCES pdf_poppler.cpp
           PRIVATE PkgConfig::POPPLER_CPP rar_opencv_core rar_image spdlog::spdlog)

rar_plugin(render SOURCES render_plugin.cpp offscreen_context.cpp overview_draw.cpp
                          ${PROJECT_SOURCE_DIR}/src/sim/scene_draw.cpp
                          ${PROJECT_SOURCE_DIR}/src/sim/part_colour.cpp
           PRIVATE PkgConfig::OSMESA rar_opencv_core rar_opencv_imgproc rar_image)
