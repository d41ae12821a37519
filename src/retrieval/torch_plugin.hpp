// rar-eval's side of librar_clip_torch.so (torch_plugin_abi.h): finds and dlopens it the
// first time CLIP is used, and wraps its C table in RAII and exceptions. Internal.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "retrieval/torch_plugin_abi.h"

namespace rar::torch_plugin {

// Where the plugin is looked for, in order: $RAR_TORCH_PLUGIN (a file); then where
// rar::plugin::candidate_paths looks for every plugin ($RAR_PLUGIN_DIR, beside the
// executable, ../lib/rar-eval, the build directory).
std::vector<std::filesystem::path> candidate_paths();

// The plugin's table, loaded once per process. Throws rar::plugin::LoadError naming the
// command and every path tried with the loader's reason when none loads.
const RarTorchPlugin& get();

// A row-major float matrix returned by a model.
struct Matrix {
  std::int64_t rows = 0, cols = 0;
  std::vector<float> values;
};

// A TorchScript module held by the plugin.
class Model {
 public:
  // Throws std::runtime_error with libtorch's reason (rar::plugin::LoadError without the plugin).
  explicit Model(const std::filesystem::path& path);
  ~Model();
  Model(const Model&) = delete;
  Model& operator=(const Model&) = delete;

  bool has_method(const char* method) const;
  // Runs `method` on a float32 (or int64) tensor of `shape`. Throws std::runtime_error.
  Matrix run(const char* method, const float* input, const std::vector<std::int64_t>& shape) const;
  Matrix run(const char* method, const std::int64_t* input,
             const std::vector<std::int64_t>& shape) const;

 private:
  Matrix run_raw(const char* method, const void* input, bool is_int64,
                 const std::vector<std::int64_t>& shape) const;
  RarTorchModel* model_ = nullptr;
};

// CLIP's reference preprocessing through the plugin: 3 x 224 x 224 floats.
std::vector<float> clip_preprocess(const std::uint8_t* rgb, int width, int height);

}  // namespace rar::torch_plugin
