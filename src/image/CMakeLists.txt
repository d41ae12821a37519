# image: PNG (libpng) and JPEG (libjpeg-turbo) files and the few pixel operations the stages
# need. Both libraries are private; image.hpp includes only the standard library.
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
rar_stage(image SOURCES png.cpp jpeg.cpp image.cpp thumbnail.cpp
          PRIVATE rar_common PNG::PNG JPEG::JPEG)
