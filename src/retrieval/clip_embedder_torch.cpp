// CLIP through libtorch. The ONLY file of the project that includes torch headers (they
// cost tens of seconds per translation unit); everything else sees rar::Embedder.
#include <torch/csrc/jit/ir/ir.h>
#include <torch/script.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "rar/dataset.hpp"
#include "rar/retrieval.hpp"
#include "rar/util.hpp"

namespace rar {
namespace {

constexpr int kInputSide = 224;
constexpr float kMean[3] = {0.48145466f, 0.4578275f, 0.40821073f};
constexpr float kStd[3] = {0.26862954f, 0.26130258f, 0.27577711f};
constexpr std::size_t kBatch = 16;

std::string checkpoint_hint() {
  return " (give the TorchScript ViT-B/32 checkpoint with --clip-model or $RAR_CLIP_MODEL; "
         "tools/fetch-clip.sh downloads it and checks its SHA-256)";
}

// PIL resamples one axis at a time into an 8-bit image; rounding after each pass keeps
// the result within PIL's fixed-point rounding of the reference.
torch::Tensor round_to_bytes(const torch::Tensor& t) {
  return torch::clamp(torch::floor(t + 0.5), 0, 255);
}

// torchvision's CenterCrop offset: int(round((size - 224) / 2.0)) with Python's
// round-half-to-even.
int centre_crop_offset(int size) {
  const int d = size - kInputSide;
  const int half = d / 2;
  if (d % 2 == 0) return half;
  return half % 2 == 0 ? half : half + 1;
}

// OpenAI's TorchScript checkpoint was traced on CUDA in half precision; like clip.load
// on a CPU, re-point its device constants at the CPU and its half casts at float.
void patch_block_for_cpu(torch::jit::Block* block) {
  for (torch::jit::Node* node : block->nodes()) {
    for (torch::jit::Block* sub : node->blocks()) patch_block_for_cpu(sub);
    if (node->kind() == c10::prim::Constant && node->hasAttribute(c10::attr::value) &&
        node->kindOf(c10::attr::value) == torch::jit::AttributeKind::s &&
        node->s(c10::attr::value).rfind("cuda", 0) == 0) {
      node->s_(c10::attr::value, "cpu");
    }
    if (node->kind() == c10::aten::to) {
      const auto inputs = node->inputs();
      for (std::size_t i = 1; i < std::min<std::size_t>(3, inputs.size()); ++i) {
        torch::jit::Node* producer = inputs[i]->node();
        if (producer->kind() == c10::prim::Constant && producer->hasAttribute(c10::attr::value) &&
            producer->kindOf(c10::attr::value) == torch::jit::AttributeKind::i &&
            producer->i(c10::attr::value) == static_cast<int64_t>(c10::ScalarType::Half)) {
          producer->i_(c10::attr::value, static_cast<int64_t>(c10::ScalarType::Float));
        }
      }
    }
  }
}

void patch_for_cpu(torch::jit::Module& module) {
  for (const torch::jit::Module& sub : module.modules())
    for (const torch::jit::Method& method : sub.get_methods())
      patch_block_for_cpu(method.graph()->block());
}

std::vector<std::vector<float>> rows_of(const torch::Tensor& out, std::size_t expected) {
  torch::Tensor t = out.to(torch::kFloat).contiguous();
  if (t.dim() != 2 || static_cast<std::size_t>(t.size(0)) != expected)
    throw std::runtime_error("CLIP model returned a tensor of shape " + c10::str(t.sizes()) +
                             ", expected [" + std::to_string(expected) + ", D]" +
                             checkpoint_hint());
  std::vector<std::vector<float>> rows;
  const float* data = t.data_ptr<float>();
  const auto d = t.size(1);
  for (std::size_t r = 0; r < expected; ++r) rows.emplace_back(data + r * d, data + (r + 1) * d);
  return rows;
}

// Checked before the vocabulary so that a missing checkpoint is the error reported.
void check_model_file(const std::filesystem::path& model) {
  if (model.empty()) throw std::runtime_error("no CLIP checkpoint given" + checkpoint_hint());
  if (!std::filesystem::is_regular_file(model))
    throw std::runtime_error("CLIP checkpoint " + model.string() + " does not exist" +
                             checkpoint_hint());
}

class ClipEmbedder final : public Embedder {
 public:
  ClipEmbedder(const std::filesystem::path& model, const std::filesystem::path& vocab)
      : tokenizer_((check_model_file(model), ClipTokenizer::load(vocab))) {
    try {
      module_ = torch::jit::load(model.string(), torch::kCPU);
    } catch (const c10::Error& e) {
      throw std::runtime_error("CLIP checkpoint " + model.string() +
                               " is not a TorchScript archive torch can load: " +
                               e.what_without_backtrace() + checkpoint_hint());
    }
    for (const char* method : {"encode_image", "encode_text"})
      if (!module_.find_method(method))
        throw std::runtime_error("CLIP checkpoint " + model.string() + " has no method " + method +
                                 checkpoint_hint());
    patch_for_cpu(module_);
    module_.to(torch::kFloat);
    module_.eval();
    fingerprint_ = "clip-torchscript-" + sha256_file(model) + "-preprocess-v1";
    dim_ = static_cast<int>(embed_texts({"a diagram"}).at(0).size());
  }

  std::string name() const override { return "clip"; }
  std::string fingerprint() const override { return fingerprint_; }
  int dim() const override { return dim_; }
  bool supports_text() const override { return true; }

  std::vector<std::vector<float>> embed_images(
      const std::vector<std::filesystem::path>& images) const override {
    std::vector<std::vector<float>> out;
    for (std::size_t start = 0; start < images.size(); start += kBatch) {
      const std::size_t n = std::min(kBatch, images.size() - start);
      torch::Tensor batch = torch::empty({static_cast<int64_t>(n), 3, kInputSide, kInputSide});
      for (std::size_t i = 0; i < n; ++i) {
        const std::vector<float> pixels = clip_preprocess_file(images[start + i]);
        batch[i].copy_(
            torch::from_blob(const_cast<float*>(pixels.data()), {3, kInputSide, kInputSide}));
      }
      auto rows = run("encode_image", batch, n);
      out.insert(out.end(), rows.begin(), rows.end());
    }
    return out;
  }

  std::vector<std::vector<float>> embed_texts(
      const std::vector<std::string>& texts) const override {
    std::vector<std::vector<float>> out;
    for (std::size_t start = 0; start < texts.size(); start += kBatch) {
      const std::size_t n = std::min(kBatch, texts.size() - start);
      torch::Tensor tokens =
          torch::empty({static_cast<int64_t>(n), ClipTokenizer::kContextLength}, torch::kLong);
      for (std::size_t i = 0; i < n; ++i) {
        std::vector<std::int64_t> ids = tokenizer_.tokenize(texts[start + i]);
        tokens[i].copy_(
            torch::from_blob(ids.data(), {ClipTokenizer::kContextLength}, torch::kLong));
      }
      auto rows = run("encode_text", tokens, n);
      out.insert(out.end(), rows.begin(), rows.end());
    }
    return out;
  }

 private:
  std::vector<std::vector<float>> run(const char* method, const torch::Tensor& input,
                                      std::size_t n) const {
    c10::InferenceMode inference;
    try {
      // run_method is not const in libtorch; the module is not modified by inference.
      auto& module = const_cast<torch::jit::Module&>(module_);
      return rows_of(module.run_method(method, input).toTensor(), n);
    } catch (const c10::Error& e) {
      throw std::runtime_error(std::string("CLIP ") + method +
                               " failed: " + e.what_without_backtrace() + checkpoint_hint());
    }
  }

  ClipTokenizer tokenizer_;
  torch::jit::Module module_;
  std::string fingerprint_;
  int dim_ = 0;
};

}  // namespace

std::vector<float> clip_preprocess(const std::uint8_t* rgb, int width, int height) {
  if (!rgb || width <= 0 || height <= 0)
    throw std::invalid_argument("clip_preprocess: empty image");
  c10::InferenceMode inference;
  // HWC bytes -> 1 x 3 x H x W floats in [0, 255].
  torch::Tensor img =
      torch::from_blob(const_cast<std::uint8_t*>(rgb), {height, width, 3}, torch::kUInt8)
          .permute({2, 0, 1})
          .unsqueeze(0)
          .to(torch::kFloat);
  // torchvision Resize(224): the shorter side becomes 224, the longer int(224*long/short).
  const bool portrait = width <= height;
  const int short_side = portrait ? width : height, long_side = portrait ? height : width;
  const int new_long = static_cast<int>(static_cast<double>(kInputSide) * long_side / short_side);
  const int new_w = portrait ? kInputSide : new_long, new_h = portrait ? new_long : kInputSide;
  // Bicubic with PIL's antialiasing (a = -0.5, support widened by the scale), one axis at
  // a time like PIL: width first, then height.
  if (new_w != width) img = round_to_bytes(at::_upsample_bicubic2d_aa(img, {height, new_w}, false));
  if (new_h != height) img = round_to_bytes(at::_upsample_bicubic2d_aa(img, {new_h, new_w}, false));
  const int top = centre_crop_offset(new_h), left = centre_crop_offset(new_w);
  img = img.index({0, torch::indexing::Slice(), torch::indexing::Slice(top, top + kInputSide),
                   torch::indexing::Slice(left, left + kInputSide)});
  const torch::Tensor mean = torch::tensor({kMean[0], kMean[1], kMean[2]}).view({3, 1, 1});
  const torch::Tensor stdev = torch::tensor({kStd[0], kStd[1], kStd[2]}).view({3, 1, 1});
  img = ((img / 255.0f - mean) / stdev).contiguous();
  const float* p = img.data_ptr<float>();
  return std::vector<float>(p, p + img.numel());
}

std::vector<float> clip_preprocess_file(const std::filesystem::path& image) {
  const cv::Mat bgr = cv::imread(image.string(), cv::IMREAD_COLOR);
  if (bgr.empty()) throw DataError(image.string() + ": cannot read image (CLIP preprocessing)");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  if (!rgb.isContinuous()) rgb = rgb.clone();
  return clip_preprocess(rgb.ptr<std::uint8_t>(), rgb.cols, rgb.rows);
}

std::unique_ptr<Embedder> make_clip_embedder(const std::filesystem::path& model,
                                             const std::filesystem::path& vocab) {
  return std::make_unique<ClipEmbedder>(model, vocab);
}

}  // namespace rar
