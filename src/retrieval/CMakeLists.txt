# retrieval: BM25 over item documents, CLIP tokenizer (ICU + zlib), embedders (CLIP through
# libtorch; a weights-free thumbnail) and a FAISS exact index of cover-page embeddings.
# FAISS (with BLAS, LAPACK, OpenMP) is in the plugin librar_faiss.so (faiss_index.cpp,
# flat_index.hpp), loaded only when an index is built or read, never by BM25.
find_package(ICU REQUIRED COMPONENTS uc)
find_package(ZLIB REQUIRED)
find_package(OpenMP REQUIRED)  # faiss-config names OpenMP::OpenMP_CXX but does not find it
find_package(faiss REQUIRED)

# libtorch lives in a plugin, librar_clip_torch.so next to rar-eval, opened with dlopen when
# CLIP runs (torch_plugin_abi.h): linked into the executable, libtorch's ~280 shared
# libraries cost about 0.45 s at every start of every command. torch_plugin.cpp is the only
# file that includes torch headers.
# Built only with -DRAR_WITH_CLIP=ON (tools/setup.sh --with-clip); without it a run that
# needs CLIP stops in its pre-flight naming that command (torch_plugin_loader.cpp).
if(RAR_WITH_CLIP)
  find_package(Torch REQUIRED)
  add_library(rar_clip_torch MODULE torch_plugin.cpp)
  target_include_directories(rar_clip_torch PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(rar_clip_torch PRIVATE ${TORCH_LIBRARIES})
  target_compile_options(rar_clip_torch PRIVATE -Wall -Wextra -fvisibility=hidden)
  set_target_properties(rar_clip_torch PROPERTIES OUTPUT_NAME rar_clip_torch
                        LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
endif()

# Heavy dependencies stay private.
rar_stage(retrieval
  SOURCES bm25.cpp clip_tokenizer.cpp thumbnail_embedder.cpp clip_embedder.cpp
          torch_plugin_loader.cpp faiss_retriever.cpp retriever.cpp corpus.cpp
  PRIVATE rar_common rar_dataset rar_assets ${CMAKE_DL_LIBS} ICU::uc ZLIB::ZLIB
          rar_image nlohmann_json::nlohmann_json
          spdlog::spdlog fmt::fmt)
rar_plugin(faiss SOURCES faiss_index.cpp PRIVATE faiss)
# The CLIP plugin is found where rar::plugin looks (torch_plugin_loader.cpp): it is built
# into the build directory, as every plugin is.
if(RAR_WITH_CLIP)
  add_dependencies(rar_retrieval rar_clip_torch)
endif()
