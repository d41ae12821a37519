cmake_minimum_required(VERSION 3.25)
project(rar-eval VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# Stages are static libraries linked into the binary and into the plugins (shared modules).
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(RAR_BUILD_TESTS "Build the GoogleTest suites" ON)
# CLIP (rag-images' default retriever) runs in the plugin librar_clip_torch.so, which needs
# libtorch (libtorch-dev: most of the Debian packages, and the slowest file to compile).
# The main job's offline predictors never use it, so tools/setup.sh builds without it;
# tools/setup.sh --with-clip (and the test command) installs libtorch and turns this on.
option(RAR_WITH_CLIP "Build the CLIP plugin librar_clip_torch.so (needs libtorch-dev)" OFF)
set(RAR_SANITIZE "" CACHE STRING "Sanitizers for every stage and test, e.g. address,undefined")
if(RAR_SANITIZE)
  add_compile_options(-fsanitize=${RAR_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${RAR_SANITIZE})
endif()
option(RAR_FUZZ "Build the libFuzzer targets in tests/fuzz (needs clang)" OFF)
if(RAR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "RAR_FUZZ needs clang: CC=clang CXX=clang++ cmake -DRAR_FUZZ=ON ...")
  endif()
  # Every library is instrumented for coverage; only the fuzz targets link libFuzzer's main.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)

# Debian ships OpenCV's per-module -dev packages without OpenCVConfig.cmake or a .pc file
# (unless the libopencv-dev meta package is installed), so the two modules the plugins use
# are found directly, once, as imported targets rar_opencv_{core,imgproc}. Image files are
# read and written by the image stage (libpng, libjpeg-turbo), not by OpenCV's imgcodecs,
# which alone depends on 140 shared libraries (GDAL, HDF5, x265, ...: `ldd libopencv_imgcodecs.so`).
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
foreach(module core imgproc)
  find_library(OPENCV_${module}_LIBRARY opencv_${module} REQUIRED)
  add_library(rar_opencv_${module} UNKNOWN IMPORTED GLOBAL)
  set_target_properties(rar_opencv_${module} PROPERTIES
    IMPORTED_LOCATION ${OPENCV_${module}_LIBRARY}
    INTERFACE_INCLUDE_DIRECTORIES ${OPENCV_INCLUDE_DIR})
endforeach()

# Third-party libraries that more than one directory links (the others are found where
# they are used).
find_package(PkgConfig REQUIRED)
pkg_check_modules(BULLET REQUIRED IMPORTED_TARGET GLOBAL bullet)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET GLOBAL osmesa)

# Compile time (docs/PERFORMANCE.md, "Build"). nlohmann/json, spdlog and fmt are parsed by
# most files of most stages; they are parsed once, into the precompiled header of
# rar_pch, which every stage reuses (REUSE_FROM: one .gch for all, so every stage is
# compiled with rar_pch's flags and definitions: rar_pch_usage gives them to each).
# RAR_PCH=OFF compiles without it (a check that every file includes what it uses).
# The header also declares nlohmann/json's parser and serializer instantiated once, in
# rar_json_instances (src/common/json_instances.hpp says why), which every stage links.
option(RAR_PCH "Precompile the third-party headers most files include" ON)
add_library(rar_pch_usage INTERFACE)
target_link_libraries(rar_pch_usage INTERFACE nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt)
set(RAR_PCH_HEADERS "${PROJECT_SOURCE_DIR}/src/common/json_instances.hpp" <spdlog/spdlog.h>
                    <fmt/format.h> <algorithm> <filesystem> <functional> <map> <memory>
                    <mutex> <optional> <string> <vector>)
if(RAR_PCH)
  add_library(rar_json_instances STATIC ${PROJECT_SOURCE_DIR}/src/common/json_instances.cpp)
  target_include_directories(rar_json_instances PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(rar_json_instances PUBLIC nlohmann_json::nlohmann_json)
  target_link_libraries(rar_pch_usage INTERFACE rar_json_instances)
  add_library(rar_pch OBJECT ${PROJECT_SOURCE_DIR}/src/common/pch.cpp)
  target_link_libraries(rar_pch PRIVATE rar_pch_usage)
  target_compile_options(rar_pch PRIVATE -Wall -Wextra -Wno-missing-field-initializers)
  target_precompile_headers(rar_pch PRIVATE ${RAR_PCH_HEADERS})
endif()
# ccache caches a file compiled with a precompiled header only with this sloppiness
# (man ccache, "PRECOMPILED HEADERS"); without it every such file is compiled every time.
foreach(lang C CXX)
  if(CMAKE_${lang}_COMPILER_LAUNCHER MATCHES "ccache" AND
     NOT CMAKE_${lang}_COMPILER_LAUNCHER MATCHES "CCACHE_SLOPPINESS")
    set(CMAKE_${lang}_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
        CCACHE_SLOPPINESS=pch_defines,time_macros ${CMAKE_${lang}_COMPILER_LAUNCHER})
  endif()
endforeach()

# Every stage is one static library: rar_<stage>, sources in src/<stage>, public header in
# include/rar/<stage>.hpp. rar_stage(NAME SOURCES ... PUBLIC ... PRIVATE ...): a dependency
# is PUBLIC only when include/rar/<stage>.hpp includes its headers (nlohmann/json, another
# stage's header); everything the .cpp files alone use is PRIVATE, so that its include
# directories and flags do not reach the stage's dependents (a static library still hands
# its private libraries on to the final link, where --as-needed keeps only those used).
function(rar_stage name)
  cmake_parse_arguments(S "" "" "SOURCES;PUBLIC;PRIVATE;DEPS" ${ARGN})
  if(S_DEPS)
    message(FATAL_ERROR "rar_stage(${name}): DEPS is gone; say PUBLIC or PRIVATE")
  endif()
  add_library(rar_${name} STATIC ${S_SOURCES})
  target_include_directories(rar_${name} PUBLIC ${PROJECT_SOURCE_DIR}/include
                                         PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(rar_${name} PUBLIC ${S_PUBLIC} PRIVATE ${S_PRIVATE} rar_pch_usage)
  target_compile_options(rar_${name} PRIVATE -Wall -Wextra -Wno-missing-field-initializers)
  if(RAR_PCH)
    target_precompile_headers(rar_${name} REUSE_FROM rar_pch)
  endif()
endfunction()

# rar_plugin(NAME SOURCES ... PRIVATE ...): the shared module librar_NAME.so, built beside
# the binary and installed to lib/rar-eval, where rar::plugin::load (include/rar/plugin.hpp)
# finds it. A plugin holds the code that calls one heavy library and that library, so that
# only the commands that use it map it. Only its entry function is exported.
# The target rar_plugins builds them all; rar-main is what the main job needs (the binary
# and every plugin), and what tools/setup.sh builds.
add_custom_target(rar_plugins)
function(rar_plugin name)
  cmake_parse_arguments(P "" "" "SOURCES;PRIVATE" ${ARGN})
  add_library(rar_${name} MODULE ${P_SOURCES})
  target_include_directories(rar_${name} PRIVATE ${PROJECT_SOURCE_DIR}/include
                                                 ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(rar_${name} PRIVATE ${P_PRIVATE})
  target_compile_options(rar_${name} PRIVATE -Wall -Wextra -Wno-missing-field-initializers
                                             -fvisibility=hidden -fvisibility-inlines-hidden)
  target_link_options(rar_${name} PRIVATE -Wl,--exclude-libs,ALL -Wl,--no-undefined)
  set_target_properties(rar_${name} PROPERTIES OUTPUT_NAME rar_${name}
                        LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  install(TARGETS rar_${name} LIBRARY DESTINATION lib/rar-eval)
  add_dependencies(rar_plugins rar_${name})
endfunction()

# Stages, in data-flow order (a stage's directory comes after those it links).
set(RAR_STAGES common image dataset config mesh metrics assets retrieval vlm parse methods predictors report tree
               runner sim view)
foreach(stage IN LISTS RAR_STAGES)
  add_subdirectory(src/${stage})
endforeach()
add_subdirectory(src/cli)
add_custom_target(rar-main ALL DEPENDS rar-eval rar_plugins)
if(RAR_WITH_CLIP)
  add_dependencies(rar-main rar_clip_torch)
endif()

# cmake --install build --prefix DIR: DIR/bin/rar-eval, the CLIP plugin where the binary
# looks for it (DIR/lib/rar-eval, src/retrieval/torch_plugin_loader.cpp) and the prompt
# templates where default_prompts_dir() (src/common/util.cpp) looks: DIR/share/rar-eval.
install(TARGETS rar-eval RUNTIME DESTINATION bin)
if(RAR_WITH_CLIP)
  install(TARGETS rar_clip_torch LIBRARY DESTINATION lib/rar-eval)
endif()
install(DIRECTORY prompts/ DESTINATION share/rar-eval/prompts)
install(DIRECTORY templates/view/ DESTINATION share/rar-eval/view)

if(RAR_FUZZ)
  add_subdirectory(tests/fuzz)
elseif(RAR_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
