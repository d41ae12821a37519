// libcurl, cairo, FAISS and libtorch live in plugins (librar_http.so, librar_plot.so,
// librar_faiss.so, librar_clip_torch.so): the binary does not link them, and a command that
// needs one that is missing stops with an error naming the command, the work it was for,
// the plugin and the path tried. Each case runs the command on the fixture dataset with
// every other plugin of the build dir in a plugin dir of its own; RAR_PLUGIN_DIR_ONLY=1
// keeps the loader away from the build dir.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "retrieval/retrieval_support.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

std::string shell_quote(const fs::path& p) { return "'" + p.string() + "'"; }

// The build dir, where rar-main puts the binary and every plugin.
fs::path build_dir() { return fs::path(RAR_EVAL_BIN).parent_path(); }

TEST(CommandPlugins, BinaryLinksNeitherCurlNorCairoNorFaissRuntimes) {
  const test::CommandResult r = test::run_command("readelf -d '" RAR_EVAL_BIN "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  ASSERT_NE(r.out.find("(NEEDED)"), std::string::npos) << r.out;
  // FAISS itself is a static library; its shared runtimes show whether it is linked.
  for (const char* lib :
       {"libcurl", "libcairo", "libgomp", "libblas", "liblapack", "libtorch", "libcrypto"})
    EXPECT_EQ(r.out.find(lib), std::string::npos) << lib << " is in DT_NEEDED:\n" << r.out;
}

struct MissingCase {
  const char* plugin;   // the file left out
  const char* command;  // what `rar-eval` runs, after --data and --work (OUT: a temp dir)
  const char* message;  // the start of the error
};

void PrintTo(const MissingCase& c, std::ostream* os) { *os << c.plugin; }

class WithoutPlugin : public ::testing::TestWithParam<MissingCase> {};

TEST_P(WithoutPlugin, NamesTheCommandThePluginAndThePathTried) {
  const MissingCase& c = GetParam();
  test::FixtureDataset data;
  TempDir work, plugins, out;
  for (const auto& entry : fs::directory_iterator(build_dir())) {
    const std::string file = entry.path().filename().string();
    if (file.starts_with("librar_") && entry.path().extension() == ".so" && file != c.plugin)
      fs::create_symlink(entry.path(), plugins.path() / file);
  }
  std::ofstream(out.path() / "not-a-checkpoint.pt") << "no TorchScript here\n";
  std::string command = c.command;
  for (std::string::size_type at; (at = command.find("OUT")) != std::string::npos;)
    command.replace(at, 3, shell_quote(out.path()));
  if (auto at = command.find("VOCAB"); at != std::string::npos) {
    RAR_REQUIRE_CLIP_VOCAB(vocab);  // read before the checkpoint is loaded
    command.replace(at, 5, shell_quote(vocab));
  }
  const test::CommandResult r = test::run_command(
      "env -u RAR_TORCH_PLUGIN RAR_PLUGIN_DIR=" + shell_quote(plugins.path()) +
      " RAR_PLUGIN_DIR_ONLY=1 '" + RAR_EVAL_BIN + "' -q --data " + shell_quote(data.root()) +
      " --work " + shell_quote(work.path()) + " " + command);
  EXPECT_NE(r.exit_code, 0) << r.out;
  EXPECT_NE(r.out.find(c.message), std::string::npos) << r.out;
  EXPECT_NE(r.out.find((plugins.path() / c.plugin).string() + ": no such file"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("RAR_PLUGIN_DIR"), std::string::npos) << r.out;
}

INSTANTIATE_TEST_SUITE_P(
    Commands, WithoutPlugin,
    ::testing::Values(
        // The pre-flight's GET /models is the run's first request.
        MissingCase{"librar_http.so",
                    "run --items Chair/tiny --method zero-shot --base-url "
                    "http://127.0.0.1:9/v1 --model m --out OUT/run",
                    "rar-eval run: an HTTP request to the VLM endpoint needs the plugin "
                    "librar_http.so"},
        MissingCase{"librar_plot.so", "report --floors complete --out OUT/report",
                    "rar-eval report: drawing the report's PNG plots needs the plugin "
                    "librar_plot.so"},
        MissingCase{"librar_faiss.so",
                    "retrieve --items Chair/tiny --method thumbnail --rag-query overview -k 2",
                    "rar-eval retrieve: the FAISS index of cover-page embeddings needs the "
                    "plugin librar_faiss.so"},
        MissingCase{"librar_clip_torch.so",
                    "retrieve --items Chair/tiny --method clip --clip-vocab VOCAB --clip-model "
                    "OUT/not-a-checkpoint.pt -k 2",
                    "rar-eval retrieve: CLIP embeddings (libtorch) need the plugin "
                    "librar_clip_torch.so, which tools/setup.sh builds only when asked: run "
                    "tools/setup.sh --with-clip"}),
    [](const ::testing::TestParamInfo<MissingCase>& info) {
      const std::string file = info.param.plugin;
      return file.substr(7, file.size() - 7 - 3);  // librar_<name>.so
    });

// tools/setup.sh builds without the CLIP plugin (-DRAR_WITH_CLIP=OFF): a run whose
// rag-images retrieves with CLIP stops in its pre-flight, before any page is rendered or any
// chat request is sent, naming the command that adds the plugin.
TEST(CommandPlugins, RunNeedingClipWithoutItsPluginStopsInThePreflightNamingSetupWithClip) {
  test::FixtureDataset data;
  TempDir work, plugins, out;
  for (const auto& entry : fs::directory_iterator(build_dir())) {
    const std::string file = entry.path().filename().string();
    if (file.starts_with("librar_") && entry.path().extension() == ".so" &&
        file != "librar_clip_torch.so")
      fs::create_symlink(entry.path(), plugins.path() / file);
  }
  test::FakeVlmServer server;
  const test::CommandResult r = test::run_command(
      "env -u RAR_TORCH_PLUGIN RAR_PLUGIN_DIR=" + shell_quote(plugins.path()) +
      " RAR_PLUGIN_DIR_ONLY=1 '" + RAR_EVAL_BIN + "' -q --data " + shell_quote(data.root()) +
      " --work " + shell_quote(work.path()) +
      " run --items Chair/tiny --method rag-images --rag-retriever clip --base-url " +
      server.base_url() + " --model m --out " + shell_quote(out.path() / "run"));
  EXPECT_EQ(r.exit_code, 2) << r.out;  // a setting to change
  EXPECT_NE(r.out.find("tools/setup.sh --with-clip"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("librar_clip_torch.so: no such file"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--rag-retriever thumbnail"), std::string::npos) << r.out;
  EXPECT_EQ(server.request_count(), 0) << r.out;  // no chat request: nothing billed
  EXPECT_FALSE(fs::exists(work.path() / "pages")) << "pages were rendered first";
}

}  // namespace
}  // namespace rar
