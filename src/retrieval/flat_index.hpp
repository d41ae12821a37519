// An exact L2 vector index, implemented by FAISS in the plugin librar_faiss.so
// (faiss_index.cpp), so that FAISS and its BLAS, LAPACK, OpenMP and Fortran runtimes are
// mapped only by the commands that build or search an index of embeddings (faiss_retriever
// .cpp); BM25 retrieval and every other command never load it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>

#include "rar/plugin.hpp"

namespace rar::retrieval_detail {

// A flat (exhaustive) index of float vectors of one dimension, searched by L2 distance.
// Row numbers are insertion order. Made by the plugin; deleting it runs the plugin's code.
class FlatIndex {
 public:
  virtual ~FlatIndex() = default;
  virtual int dim() const = 0;
  virtual std::int64_t size() const = 0;  // vectors added so far
  // Appends n vectors of dim() floats each, row-major.
  virtual void add(std::int64_t n, const float* vectors) = 0;
  // The k nearest rows to one query of dim() floats, nearest first: their squared L2
  // distances and row numbers (-1 where fewer than k rows exist); ties in insertion order.
  virtual void search(const float* query, std::int64_t k, float* distances,
                      std::int64_t* rows) const = 0;
  // Saves the index in FAISS's file format. Throws std::runtime_error naming the file.
  virtual void write(const std::filesystem::path& file) const = 0;
};

struct FaissPluginTable {
  static constexpr int kAbi = 1;  // bump when this struct or FlatIndex change
  rar::plugin::PluginHeader header;
  std::unique_ptr<FlatIndex> (*make_flat_l2)(int dim);
  // Reads a file that write() saved. Throws std::runtime_error naming the file when it is
  // unreadable or not a flat L2 index.
  std::unique_ptr<FlatIndex> (*read_flat_l2)(const std::filesystem::path& file);
};

inline constexpr const char* kFaissPluginFile = "librar_faiss.so";
inline constexpr const char* kFaissPluginEntry = "rar_faiss_plugin";

// The loaded plugin's table (loaded on the first call). Throws rar::plugin::LoadError naming
// the command and every path tried when it cannot be loaded.
inline const FaissPluginTable& faiss_plugin() {
  return rar::plugin::load<FaissPluginTable>(kFaissPluginFile, kFaissPluginEntry,
                                             "the FAISS index of cover-page embeddings");
}

}  // namespace rar::retrieval_detail
