// Finds librar_clip_torch.so where rar::plugin (include/rar/plugin.hpp) finds every
// plugin, after $RAR_TORCH_PLUGIN, and reports a failure in the same words. Its table is
// the plain C one of torch_plugin_abi.h (no PluginHeader), so the dlopen is done here.
#include <dlfcn.h>

#include <cstdlib>
#include <mutex>
#include <stdexcept>

#include "rar/plugin.hpp"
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
      const char* error = dlerror();
      *why += "\n  " + path.string() + ": " + (error ? error : "dlopen failed");
      continue;
    }
    auto entry = reinterpret_cast<RarTorchPluginEntry>(dlsym(handle, RAR_TORCH_PLUGIN_ENTRY));
    const RarTorchPlugin* plugin = entry ? entry() : nullptr;
    if (!plugin) {
      *why += "\n  " + path.string() + ": no entry function " + RAR_TORCH_PLUGIN_ENTRY;
      continue;
    }
    if (plugin->abi_version != RAR_TORCH_PLUGIN_ABI_VERSION) {
      *why += "\n  " + path.string() + ": built for another rar-eval (torch plugin ABI " +
              std::to_string(plugin->abi_version) + "; this binary needs ABI " +
              std::to_string(RAR_TORCH_PLUGIN_ABI_VERSION) + "): rebuild or reinstall rar-eval";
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
  for (auto& path : rar::plugin::candidate_paths(kFileName)) paths.push_back(std::move(path));
  return paths;
}

const RarTorchPlugin& get() {
  static std::once_flag once;
  static const RarTorchPlugin* plugin = nullptr;
  static std::string why;
  std::call_once(once, [] { plugin = load_plugin(&why); });
  if (!plugin) {
    const std::string& command = rar::plugin::command();
    throw rar::plugin::LoadError(
        (command.empty() ? std::string("rar-eval") : "rar-eval " + command) +
        ": CLIP embeddings (libtorch) need the plugin " + kFileName +
        ", which tools/setup.sh builds only when asked: run tools/setup.sh --with-clip (it "
        "installs libtorch-dev and configures -DRAR_WITH_CLIP=ON), or set $RAR_TORCH_PLUGIN to "
        "the plugin's path or $RAR_PLUGIN_DIR to the directory holding it; tried:" +
        why);
  }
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

namespace rar {
void require_clip_runtime() { torch_plugin::get(); }
}  // namespace rar
