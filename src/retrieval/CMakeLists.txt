# retrieval: BM25 over item documents, CLIP tokenizer (ICU + zlib), embedders (CLIP through
# libtorch; a weights-free thumbnail) and a FAISS exact index of cover-page embeddings.
find_package(ICU REQUIRED COMPONENTS uc)
find_package(ZLIB REQUIRED)
find_package(OpenMP REQUIRED)  # faiss-config names OpenMP::OpenMP_CXX but does not find it
find_package(faiss REQUIRED)
find_package(Torch REQUIRED)


rar_stage(retrieval
  SOURCES bm25.cpp clip_tokenizer.cpp thumbnail_embedder.cpp clip_embedder_torch.cpp
          faiss_retriever.cpp retriever.cpp corpus.cpp
  DEPS rar_common rar_dataset rar_assets)
# Heavy dependencies stay private: only clip_embedder_torch.cpp includes torch headers,
# only faiss_retriever.cpp includes FAISS.
target_link_libraries(rar_retrieval PRIVATE ${TORCH_LIBRARIES} faiss ICU::uc ZLIB::ZLIB
                      rar_opencv_core rar_opencv_imgproc rar_opencv_imgcodecs
                      nlohmann_json::nlohmann_json spdlog::spdlog)
target_compile_definitions(rar_retrieval PRIVATE
  RAR_PROMPTS_DIR="${PROJECT_SOURCE_DIR}/prompts")
