# image: PNG (libpng) and JPEG (libjpeg-turbo) files and the few pixel operations the stages
# need. Both libraries are private; image.hpp includes only the standard library.
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
rar_stage(image SOURCES png.cpp jpeg.cpp image.cpp thumbnail.cpp
          PRIVATE rar_common PNG::PNG JPEG::JPEG)
# The resize loops (rar::resize_area, which makes every thumbnail) vectorize under -O3's cost
# model and not under -O2's: about 1.7x faster on a 100-dpi page (docs/PERFORMANCE.md,
# "Viewer"). Optimized builds only; a Debug or sanitizer build keeps its own flags.
set_source_files_properties(image.cpp PROPERTIES
  COMPILE_OPTIONS "$<$<CONFIG:Release,RelWithDebInfo>:-O3>")
