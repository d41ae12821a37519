// The assets' libraries live in plugins (librar_pdf.so, librar_render.so, librar_mesh_io.so):
// the binary does not link them, and `rar-eval prepare` without one of them stops with an
// error naming the command, the work it was for and the plugin, and leaves no overview in
// the cache (a missing mesh reader is not a missing mesh); a prepare that finds everything
// in the work dir loads none. RAR_PLUGIN_DIR_ONLY=1 keeps the loader away from the build
// dir, so a plugin can be missing for the binary under test.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "assets_support.hpp"
#include "fixture_dataset.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::shell_quote;
using test::TempDir;

// The build dir, where rar-main puts the binary and every plugin.
fs::path build_dir() { return fs::path(RAR_EVAL_BIN).parent_path(); }

// `rar-eval prepare` on the fixture dataset with only `plugins` (symlinked from the build
// dir) in a plugin dir of this test's own, beside librar_crypto.so, which every command that
// hashes needs (the cache keys).
struct PrepareWithout {
  test::FixtureDataset data;
  TempDir work, plugins;
  test::CommandResult result;

  explicit PrepareWithout(const std::vector<std::string>& present) {
    for (const std::string& file : present)
      fs::create_symlink(build_dir() / file, plugins.path() / file);
    fs::create_symlink(build_dir() / "librar_crypto.so", plugins.path() / "librar_crypto.so");
    result = again();
  }
  // prepare once more on the same work dir, with the same plugin dir.
  test::CommandResult again() const { return rar_eval("prepare"); }
  // Another command on the same dataset, work dir and plugin dir.
  test::CommandResult rar_eval(const std::string& command) const {
    return test::run_command("RAR_PLUGIN_DIR=" + shell_quote(plugins.path()) +
                             " RAR_PLUGIN_DIR_ONLY=1 '" + RAR_EVAL_BIN + "' --data " +
                             shell_quote(data.root()) + " --work " + shell_quote(work.path()) +
                             " " + command);
  }
  void remove_plugins() const {
    for (const auto& entry : fs::directory_iterator(plugins.path()))
      if (entry.path().filename() != "librar_crypto.so") fs::remove(entry.path());
  }
  bool says(const std::string& text) const { return result.out.find(text) != std::string::npos; }
  bool overviews_cached() const {
    std::error_code ec;
    return fs::exists(work.path() / "overviews", ec) && !fs::is_empty(work.path() / "overviews");
  }
};

TEST(AssetPlugins, BinaryLinksNeitherOsMesaNorPopplerNorAssimp) {
  const test::CommandResult r = test::run_command("readelf -d '" RAR_EVAL_BIN "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  ASSERT_NE(r.out.find("(NEEDED)"), std::string::npos) << r.out;
  for (const char* lib : {"libOSMesa", "libpoppler", "libassimp", "libGL"})
    EXPECT_EQ(r.out.find(lib), std::string::npos) << lib << " is in DT_NEEDED:\n" << r.out;
}

TEST(AssetPlugins, PrepareWithoutThePdfPluginNamesItAndTheCommand) {
  const PrepareWithout run({});
  EXPECT_NE(run.result.exit_code, 0) << run.result.out;
  EXPECT_TRUE(run.says("rar-eval prepare: reading manual PDFs needs the plugin librar_pdf.so"))
      << run.result.out;
  EXPECT_TRUE(run.says((run.plugins.path() / "librar_pdf.so").string() + ": no such file"))
      << run.result.out;
  EXPECT_TRUE(run.says("RAR_PLUGIN_DIR")) << run.result.out;
}

TEST(AssetPlugins, PrepareWithoutTheRenderPluginNamesItAndCachesNoOverview) {
  const PrepareWithout run({"librar_pdf.so", "librar_mesh_io.so"});
  EXPECT_NE(run.result.exit_code, 0) << run.result.out;
  EXPECT_TRUE(
      run.says("rar-eval prepare: rendering parts overviews needs the plugin librar_render.so"))
      << run.result.out;
  EXPECT_TRUE(run.says((run.plugins.path() / "librar_render.so").string() + ": no such file"))
      << run.result.out;
  EXPECT_FALSE(run.overviews_cached());
  // The pages were made before the overviews were attempted.
  EXPECT_TRUE(fs::exists(run.work.path() / "pages")) << run.result.out;
}

TEST(AssetPlugins, PrepareWithoutTheMeshPluginNamesItAndDrawsNoPlaceholders) {
  const PrepareWithout run({"librar_pdf.so", "librar_render.so"});
  EXPECT_NE(run.result.exit_code, 0) << run.result.out;
  EXPECT_TRUE(
      run.says("rar-eval prepare: reading part meshes (OBJ) needs the plugin librar_mesh_io.so"))
      << run.result.out;
  EXPECT_FALSE(run.says("placeholder")) << run.result.out;
  EXPECT_FALSE(run.overviews_cached());
}

// Occurrences of `text` in `out`.
std::size_t count(const std::string& out, const std::string& text) {
  std::size_t n = 0;
  for (std::size_t at = out.find(text); at != std::string::npos; at = out.find(text, at + 1)) ++n;
  return n;
}

// Without librar_mesh_io.so the predictors stop with one error, rather than one per item
// (or per training item) scored as empty.
TEST(AssetPlugins, PredictorsWithoutTheMeshPluginStopWithOneError) {
  const PrepareWithout run({});
  for (const char* methods : {"geometric", "shape-prior"}) {
    const test::CommandResult r =
        run.rar_eval(std::string("predictors score --no-cache --methods ") + methods);
    EXPECT_NE(r.exit_code, 0) << r.out;
    EXPECT_EQ(count(r.out,
                    "rar-eval predictors score: reading part meshes (OBJ) needs the plugin "
                    "librar_mesh_io.so"),
              1u)
        << methods << ":\n"
        << r.out;
  }
}

TEST(AssetPlugins, SimFramesWithoutTheRenderPluginNameIt) {
  const PrepareWithout run({});
  const test::CommandResult r = run.rar_eval(
      "sim --item Chair/tiny --out " + shell_quote(run.work.path() / "sim") + " --contact-sheet");
  EXPECT_NE(r.exit_code, 0) << r.out;
  EXPECT_NE(
      r.out.find("rar-eval sim: rendering simulator frames needs the plugin librar_render.so"),
      std::string::npos)
      << r.out;
  // Without frames the episode needs no plugin but the hashing one.
  const test::CommandResult plain =
      run.rar_eval("sim --item Chair/tiny --out " + shell_quote(run.work.path() / "sim"));
  EXPECT_EQ(plain.exit_code, 0) << plain.out;
}

// A second prepare finds every page and overview in the work dir, so it loads no plugin but
// the hashing one.
TEST(AssetPlugins, PrepareWithEveryPluginWorksAndAgainWithNoneFindsAllCached) {
  const PrepareWithout run({"librar_pdf.so", "librar_render.so", "librar_mesh_io.so"});
  EXPECT_EQ(run.result.exit_code, 0) << run.result.out;
  EXPECT_TRUE(run.overviews_cached()) << run.result.out;
  run.remove_plugins();
  const test::CommandResult second = run.again();
  EXPECT_EQ(second.exit_code, 0) << second.out;
  EXPECT_NE(second.out.find("(0 rendered, 12 cached)"), std::string::npos) << second.out;
  EXPECT_NE(second.out.find("(0 rendered, 6 cached)"), std::string::npos) << second.out;
}

}  // namespace
}  // namespace rar
