#include <dlfcn.h>

#include <cstdlib>
#include <mutex>
#include <stdexcept>

#include "retrieval/torch_plugin.hpp"

namespace rar::torch_plugin {
namespace {

constexpr const char* kFileName = "librar_clip_torch.so";

// Throws std::runtime_error(context + ": " + message) when the plugin reported an error.
void check(char* message, const std::string& context) {
  if (!message) return;
  std::string text = context + ": " + message;
  get().free_message(message);
  throw std::runtime_error(text);
}

const RarTorchPlugin* load_plugin(std::string* why) {
  for (const std::filesystem::path& path : candidate_paths()) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) {
      *why += "\n  " + path.string() + ": no such file";
      continue;
    }
    // RTLD_LOCAL: libtorch's symbols stay out of the global namespace. Never closed, as
    // libtorch registers operators at load time and does not support unloading.
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
      *why += "\n  " + path.string() + ": " + dlerror();
      continue;
    }
    auto entry = reinterpret_cast<RarTorchPluginEntry>(dlsym(handle, RAR_TORCH_PLUGIN_ENTRY));
    const RarTorchPlugin* plugin = entry ? entry() : nullptr;
    if (!plugin || plugin->abi_version != RAR_TORCH_PLUGIN_ABI_VERSION) {
      *why += "\n  " + path.string() + ": not a rar-eval torch plugin of ABI version " +
              std::to_string(RAR_TORCH_PLUGIN_ABI_VERSION) + " (rebuild rar-eval)";
      continue;
    }
    return plugin;
  }
  return nullptr;
}

}  // namespace

std::vector<std::filesystem::path> candidate_paths() {
  std::vector<std::filesystem::path> paths;
  if (const char* env = std::getenv("RAR_TORCH_PLUGIN"); env && *env) paths.emplace_back(env);
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    paths.push_back(exe.parent_path() / kFileName);
    paths.push_back(exe.parent_path().parent_path() / "lib" / "rar-eval" / kFileName);
  }
  paths.emplace_back(RAR_TORCH_PLUGIN_BUILD_PATH);
  return paths;
}

const RarTorchPlugin& get() {
  static std::once_flag once;
  static const RarTorchPlugin* plugin = nullptr;
  static std::string why;
  std::call_once(once, [] { plugin = load_plugin(&why); });
  if (!plugin)
    throw std::runtime_error(std::string("CLIP needs libtorch through ") + kFileName +
                             ", which is built with rar-eval (set $RAR_TORCH_PLUGIN to give "
                             "its path); tried:" +
                             why);
  return *plugin;
}

Model::Model(const std::filesystem::path& path) {
  check(get().load(path.c_str(), &model_), path.string());
}

Model::~Model() {
  if (model_) get().release(model_);
}

bool Model::has_method(const char* method) const { return get().has_method(model_, method) != 0; }

Matrix Model::run(const char* method, const float* input,
                  const std::vector<std::int64_t>& shape) const {
  return run_raw(method, input, false, shape);
}

Matrix Model::run(const char* method, const std::int64_t* input,
                  const std::vector<std::int64_t>& shape) const {
  return run_raw(method, input, true, shape);
}

Matrix Model::run_raw(const char* method, const void* input, bool is_int64,
                      const std::vector<std::int64_t>& shape) const {
  float* out = nullptr;
  Matrix m;
  check(get().run(model_, method, input, is_int64 ? 1 : 0, shape.data(),
                  static_cast<int>(shape.size()), &out, &m.rows, &m.cols),
        method);
  m.values.assign(out, out + m.rows * m.cols);
  get().free_buffer(out);
  return m;
}

std::vector<float> clip_preprocess(const std::uint8_t* rgb, int width, int height) {
  std::vector<float> out(3 * 224 * 224);
  check(get().clip_preprocess(rgb, width, height, out.data()), "CLIP preprocessing");
  return out;
}

}  // namespace rar::torch_plugin
