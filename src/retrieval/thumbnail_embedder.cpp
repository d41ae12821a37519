// The weights-free embedder: an image shrunk to a small grey square. It captures layout
// and ink density, nothing semantic; it is here so image retrieval runs without CLIP.
#include <numeric>
#include <stdexcept>

#include "rar/dataset.hpp"
#include "rar/image.hpp"
#include "rar/retrieval.hpp"

namespace rar {
namespace {

class ThumbnailEmbedder final : public Embedder {
 public:
  explicit ThumbnailEmbedder(int side) : side_(side) {
    if (side < 2 || side > 256)
      throw std::invalid_argument("thumbnail embedder: side must be in [2, 256], got " +
                                  std::to_string(side));
  }
  std::string name() const override { return "thumbnail"; }
  std::string fingerprint() const override {
    // v2: decoded by the image stage (grey from the RGB decode with OpenCV's RGB2GRAY
    // weights, alpha on white), which can differ from v1's cv::imread by a grey level.
    return "thumbnail-v2-grey-area-meancentred-side" + std::to_string(side_);
  }
  int dim() const override { return side_ * side_; }

  std::vector<std::vector<float>> embed_images(
      const std::vector<std::filesystem::path>& images) const override {
    std::vector<std::vector<float>> out;
    out.reserve(images.size());
    for (const auto& path : images) out.push_back(embed(path));
    return out;
  }
  bool supports_text() const override { return false; }
  std::vector<std::vector<float>> embed_texts(const std::vector<std::string>&) const override {
    throw std::logic_error(
        "the thumbnail embedder has no text encoder: use --rag-query overview with it");
  }

 private:
  std::vector<float> embed(const std::filesystem::path& path) const {
    Image small;
    try {
      small = resize_area(to_grey8(read_image(path)), side_, side_);
    } catch (const std::runtime_error& e) {
      throw DataError(std::string(e.what()) + " (thumbnail embedder)");
    }
    std::vector<float> f(small.data.size());
    for (std::size_t i = 0; i < f.size(); ++i) f[i] = small.data[i] / 255.0f;
    // Mean-centring makes the cosine compare the pattern of ink, not the paper's brightness.
    const float mean = std::accumulate(f.begin(), f.end(), 0.0) / static_cast<double>(f.size());
    for (float& v : f) v -= mean;
    return f;
  }
  int side_;
};

}  // namespace

std::unique_ptr<Embedder> make_thumbnail_embedder(int side) {
  return std::make_unique<ThumbnailEmbedder>(side);
}

}  // namespace rar
