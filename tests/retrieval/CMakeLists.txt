rar_test(retrieval_bm25_test SOURCES bm25_test.cpp DEPS rar_retrieval rar_dataset)
rar_test(retrieval_clip_tokenizer_test SOURCES clip_tokenizer_test.cpp DEPS rar_retrieval)
rar_test(retrieval_faiss_test SOURCES faiss_test.cpp
         DEPS rar_retrieval rar_common rar_image)
# Plumbing tests of the libtorch CLIP embedder (a random-weight model made at test time):
# they need the plugin, so they exist only in a build with it (the test command's).
if(RAR_WITH_CLIP)
  rar_test(retrieval_clip_plumbing_test SOURCES clip_plumbing_test.cpp
           DEPS rar_retrieval rar_common rar_image)
else()
  message(STATUS "retrieval_clip_plumbing_test not built: RAR_WITH_CLIP is OFF")
endif()
rar_test(retrieval_cli_test SOURCES cli_test.cpp DEPS nlohmann_json::nlohmann_json)
