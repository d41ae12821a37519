// FlatIndex (flat_index.hpp) over faiss::IndexFlatL2, built into librar_faiss.so: the only
// file that includes FAISS. FAISS's own exceptions are turned into std::runtime_error
// naming the file, so that no type of the plugin's crosses the boundary.
#include <faiss/IndexFlat.h>
#include <faiss/index_io.h>

#include <stdexcept>

#include "retrieval/flat_index.hpp"

namespace rar::retrieval_detail {
namespace {

using Idx = faiss::Index::idx_t;  // faiss 1.7.3 keeps it in Index

class FaissFlatIndex final : public FlatIndex {
 public:
  explicit FaissFlatIndex(std::unique_ptr<faiss::IndexFlatL2> index) : index_(std::move(index)) {}

  int dim() const override { return index_->d; }
  std::int64_t size() const override { return index_->ntotal; }
  void add(std::int64_t n, const float* vectors) override {
    index_->add(static_cast<Idx>(n), vectors);
  }
  void search(const float* query, std::int64_t k, float* distances,
              std::int64_t* rows) const override {
    static_assert(sizeof(Idx) == sizeof(std::int64_t));
    index_->search(1, query, static_cast<Idx>(k), distances, reinterpret_cast<Idx*>(rows));
  }
  void write(const std::filesystem::path& file) const override {
    try {
      faiss::write_index(index_.get(), file.c_str());
    } catch (const std::exception& e) {
      throw std::runtime_error("cannot write the index " + file.string() + ": " + e.what());
    }
  }

 private:
  std::unique_ptr<faiss::IndexFlatL2> index_;
};

std::unique_ptr<FlatIndex> make_flat_l2(int dim) {
  return std::make_unique<FaissFlatIndex>(std::make_unique<faiss::IndexFlatL2>(dim));
}

std::unique_ptr<FlatIndex> read_flat_l2(const std::filesystem::path& file) {
  std::unique_ptr<faiss::Index> index;
  try {
    index.reset(faiss::read_index(file.c_str()));
  } catch (const std::exception& e) {
    throw std::runtime_error("cannot read the index " + file.string() + ": " + e.what());
  }
  auto* flat = dynamic_cast<faiss::IndexFlatL2*>(index.get());
  if (!flat) throw std::runtime_error(file.string() + " is not a flat L2 index");
  index.release();
  return std::make_unique<FaissFlatIndex>(std::unique_ptr<faiss::IndexFlatL2>(flat));
}

const FaissPluginTable kTable{
    {FaissPluginTable::kAbi, sizeof(FaissPluginTable)}, make_flat_l2, read_flat_l2};

}  // namespace
}  // namespace rar::retrieval_detail

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_faiss_plugin() {
  return &rar::retrieval_detail::kTable.header;
}
