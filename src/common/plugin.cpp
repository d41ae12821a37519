#include "rar/plugin.hpp"

#include <dlfcn.h>

#include <cstdlib>
#include <map>
#include <mutex>
#include <stdexcept>

namespace rar::plugin {
namespace {

std::string& command_storage() {
  static std::string name;
  return name;
}

struct Loaded {
  const PluginHeader* table = nullptr;
  std::string why;  // every path tried, when table is null
};

using EntryFn = const PluginHeader* (*)();

Loaded try_load(std::string_view file, const char* entry, int abi, unsigned size) {
  Loaded result;
  for (const std::filesystem::path& path : candidate_paths(file)) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) {
      result.why += "\n  " + path.string() + ": no such file";
      continue;
    }
    // RTLD_LOCAL keeps each plugin's libraries out of the global namespace; plugins are
    // never closed, since several of their libraries (libtorch, LLVM) cannot be unloaded.
    void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!handle) {
      const char* error = dlerror();
      result.why += "\n  " + path.string() + ": " + (error ? error : "dlopen failed");
      continue;
    }
    auto fn = reinterpret_cast<EntryFn>(dlsym(handle, entry));
    const PluginHeader* table = fn ? fn() : nullptr;
    if (!table) {
      result.why += "\n  " + path.string() + ": no entry function " + entry;
      continue;
    }
    if (table->abi != abi || table->size != size) {
      result.why += "\n  " + path.string() + ": built for another rar-eval (table ABI " +
                    std::to_string(table->abi) + ", " + std::to_string(table->size) +
                    " bytes; this binary needs ABI " + std::to_string(abi) + ", " +
                    std::to_string(size) + " bytes): rebuild or reinstall rar-eval";
      continue;
    }
    result.table = table;
    return result;
  }
  return result;
}

}  // namespace

void set_command(std::string name) { command_storage() = std::move(name); }
const std::string& command() { return command_storage(); }

std::vector<std::filesystem::path> candidate_paths(std::string_view file) {
  std::vector<std::filesystem::path> paths;
  if (const char* dir = std::getenv("RAR_PLUGIN_DIR"); dir && *dir) {
    paths.push_back(std::filesystem::path(dir) / file);
    if (const char* only = std::getenv("RAR_PLUGIN_DIR_ONLY");
        only && std::string_view(only) == "1")
      return paths;
  }
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    paths.push_back(exe.parent_path() / file);
    paths.push_back(exe.parent_path().parent_path() / "lib" / "rar-eval" / file);
  }
  paths.push_back(std::filesystem::path(RAR_PLUGIN_BUILD_DIR) / file);
  return paths;
}

const PluginHeader& load(std::string_view file, const char* entry, int abi, unsigned size,
                         std::string_view purpose) {
  static std::mutex mu;
  static std::map<std::string, Loaded, std::less<>> loaded;
  std::lock_guard lock(mu);
  auto it = loaded.find(file);
  if (it == loaded.end())
    it = loaded.emplace(std::string(file), try_load(file, entry, abi, size)).first;
  if (it->second.table) return *it->second.table;
  const std::string& cmd = command();
  throw LoadError((cmd.empty() ? std::string("rar-eval") : "rar-eval " + cmd) + ": " +
                  std::string(purpose) + " needs the plugin " + std::string(file) +
                  ", which is built and installed with rar-eval (set $RAR_PLUGIN_DIR "
                  "to the directory holding it); tried:" +
                  it->second.why);
}

}  // namespace rar::plugin
