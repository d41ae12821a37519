// librar_clip_torch.so: the ONLY file of the project that includes torch headers (they cost
// tens of seconds per translation unit) and the only binary that links libtorch. rar-eval
// loads it with dlopen when CLIP runs (torch_plugin_loader.cpp); its interface is the C
// table of torch_plugin_abi.h, so no exception or C++ object crosses the boundary.
#include <torch/csrc/jit/ir/ir.h>
#include <torch/script.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>

#include "retrieval/torch_plugin_abi.h"

struct RarTorchModel {
  torch::jit::Module module;
};

namespace {

constexpr int kInputSide = 224;
constexpr float kMean[3] = {0.48145466f, 0.4578275f, 0.40821073f};
constexpr float kStd[3] = {0.26862954f, 0.26130258f, 0.27577711f};

char* message(const std::string& text) {
  char* m = static_cast<char*>(std::malloc(text.size() + 1));
  if (m) std::memcpy(m, text.c_str(), text.size() + 1);
  return m;
}

// Runs fn, turning every exception into a message; torch's without its C++ backtrace.
template <class Fn>
char* guarded(Fn&& fn) {
  try {
    fn();
    return nullptr;
  } catch (const c10::Error& e) {
    return message(e.what_without_backtrace());
  } catch (const std::exception& e) {
    return message(e.what());
  } catch (...) {
    return message("unknown exception in libtorch");
  }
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

char* load(const char* path, RarTorchModel** model) {
  *model = nullptr;
  return guarded([&] {
    auto m = std::make_unique<RarTorchModel>();
    m->module = torch::jit::load(path, torch::kCPU);
    patch_for_cpu(m->module);
    m->module.to(torch::kFloat);
    m->module.eval();
    *model = m.release();
  });
}

void release(RarTorchModel* model) { delete model; }

int has_method(const RarTorchModel* model, const char* method) {
  return model->module.find_method(method).has_value() ? 1 : 0;
}

char* run(RarTorchModel* model, const char* method, const void* input, int is_int64,
          const int64_t* shape, int ndim, float** out, int64_t* rows, int64_t* cols) {
  *out = nullptr;
  return guarded([&] {
    c10::InferenceMode inference;
    const torch::Tensor in =
        torch::from_blob(const_cast<void*>(input), c10::IntArrayRef(shape, ndim),
                         is_int64 ? torch::kLong : torch::kFloat);
    const torch::Tensor t =
        model->module.run_method(method, in).toTensor().to(torch::kFloat).contiguous();
    if (t.dim() != 2)
      throw std::runtime_error("returned a tensor of shape " + c10::str(t.sizes()) +
                               ", expected [N, D]");
    *rows = t.size(0);
    *cols = t.size(1);
    *out = static_cast<float*>(std::malloc(sizeof(float) * std::max<int64_t>(1, t.numel())));
    if (!*out) throw std::bad_alloc();
    std::memcpy(*out, t.data_ptr<float>(), sizeof(float) * t.numel());
  });
}

char* clip_preprocess(const uint8_t* rgb, int width, int height, float* out) {
  return guarded([&] {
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
    if (new_w != width)
      img = round_to_bytes(at::_upsample_bicubic2d_aa(img, {height, new_w}, false));
    if (new_h != height)
      img = round_to_bytes(at::_upsample_bicubic2d_aa(img, {new_h, new_w}, false));
    const int top = centre_crop_offset(new_h), left = centre_crop_offset(new_w);
    img = img.index({0, torch::indexing::Slice(), torch::indexing::Slice(top, top + kInputSide),
                     torch::indexing::Slice(left, left + kInputSide)});
    const torch::Tensor mean = torch::tensor({kMean[0], kMean[1], kMean[2]}).view({3, 1, 1});
    const torch::Tensor stdev = torch::tensor({kStd[0], kStd[1], kStd[2]}).view({3, 1, 1});
    img = ((img / 255.0f - mean) / stdev).contiguous();
    std::memcpy(out, img.data_ptr<float>(), sizeof(float) * img.numel());
  });
}

void free_buffer(float* buffer) { std::free(buffer); }
void free_message(char* m) { std::free(m); }

const RarTorchPlugin kPlugin = {RAR_TORCH_PLUGIN_ABI_VERSION,
                                load,
                                release,
                                has_method,
                                run,
                                clip_preprocess,
                                free_buffer,
                                free_message};

}  // namespace

extern "C" __attribute__((visibility("default"))) const RarTorchPlugin* rar_torch_plugin_v1() {
  return &kPlugin;
}
