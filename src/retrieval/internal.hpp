// Pieces shared by the retrieval stage's implementation files; not part of the API.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "rar/file_hashes.hpp"
#include "rar/retrieval.hpp"

namespace rar {

// The pages handed on for a retrieved item: {0} for the cover, every page for all; none
// when the page count is unknown (ItemDocument::kUnknownPageCount).
std::vector<int> pages_of(const ItemDocument& doc, PageScope scope);

std::unique_ptr<Retriever> make_faiss_retriever(const Corpus& corpus,
                                                const RetrievalOptions& options,
                                                std::unique_ptr<Embedder> embedder);

// FileHashCache and file_hash_cache_path: rar/file_hashes.hpp.

}  // namespace rar
