// Plugins: shared modules that hold the heavy third-party libraries (OSMesa and its LLVM,
// poppler, libcurl, cairo, OpenCV, assimp, FAISS, libtorch), loaded by the command that
// first needs one, so that `rar-eval --version` or `rar-eval score` never maps them.
//
// A plugin is built from this tree by rar_plugin() (CMakeLists.txt) as librar_<name>.so and
// exports one extern "C" entry function returning a pointer to its table. The table's type
// is private to the stage that owns the plugin; it begins with a PluginHeader so that a
// stale plugin from another build is refused instead of called.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace rar::plugin {

// First member of every plugin table. `abi` is the owning stage's version of the table
// (bump it when the table changes); `size` is sizeof the table as the plugin saw it.
struct PluginHeader {
  int abi;
  unsigned size;
};

// What load() throws when a plugin cannot be used: a setup problem of the installation,
// never a fault of the input being processed, so per-item error handling (a mesh drawn as
// a placeholder, an item reported failed) must let it through.
struct LoadError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Names the running command ("run", "report") in loader errors; set once by main().
void set_command(std::string command);
const std::string& command();

// Where librar_<name>.so is looked for, in order: $RAR_PLUGIN_DIR; beside the executable;
// ../lib/rar-eval from it (an installed copy); the build directory it was built in.
// With RAR_PLUGIN_DIR_ONLY=1 (and $RAR_PLUGIN_DIR set) only $RAR_PLUGIN_DIR is searched, so
// a test can make a plugin missing for a binary that would otherwise find its build dir.
std::vector<std::filesystem::path> candidate_paths(std::string_view file);

// Loads `file` (e.g. "librar_http.so") once per process, RTLD_NOW | RTLD_LOCAL, never
// unloaded, and returns what its entry function `entry` returns, checked against `abi`
// and `size`. `purpose` says what the plugin was needed for ("HTTP requests to the VLM").
// Throws LoadError naming the command, the purpose, and every path tried with why
// it failed (missing, dlopen's error, no entry, or a table of another ABI).
const PluginHeader& load(std::string_view file, const char* entry, int abi, unsigned size,
                         std::string_view purpose);

// Typed form: Table is the plugin's table struct, whose first member is a PluginHeader
// named `header`, and Table::kAbi its ABI version.
template <class Table>
const Table& load(std::string_view file, const char* entry, std::string_view purpose) {
  return reinterpret_cast<const Table&>(
      load(file, entry, Table::kAbi, static_cast<unsigned>(sizeof(Table)), purpose));
}

}  // namespace rar::plugin
