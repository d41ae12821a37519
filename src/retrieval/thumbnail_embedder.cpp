// The weights-free embedder: an image shrunk to a small grey square. It captures layout
// and ink density, nothing semantic; it is here so image retrieval runs without CLIP.
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "rar/dataset.hpp"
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
    return "thumbnail-v1-grey-area-meancentred-side" + std::to_string(side_);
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
    const cv::Mat grey = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (grey.empty()) throw DataError(path.string() + ": cannot read image (thumbnail embedder)");
    cv::Mat small;
    cv::resize(grey, small, cv::Size(side_, side_), 0, 0, cv::INTER_AREA);
    cv::Mat f;
    small.convertTo(f, CV_32F, 1.0 / 255.0);
    // Mean-centring makes the cosine compare the pattern of ink, not the paper's brightness.
    f -= cv::mean(f)[0];
    return std::vector<float>(f.begin<float>(), f.end<float>());
  }
  int side_;
};

}  // namespace

std::unique_ptr<Embedder> make_thumbnail_embedder(int side) {
  return std::make_unique<ThumbnailEmbedder>(side);
}

}  // namespace rar
