// browser-make-results OUT: the results a viewer site is built from in the browser test.
//
// Writes the fixture dataset (tests/fixture_dataset.hpp) to OUT/data, then runs the real
// `rar-eval run` on all of its items into OUT/results-vlm (zero-shot and rag-images with the
// weights-free thumbnail retriever, against the in-process fake server, one request at a
// time) and OUT/results-offline (the offline predictors). The first answer of the VLM run
// is hostile HTML, so the browser test can check that the site shows it as text and runs
// none of it; the second has nothing parsable (a parse_error line). Exit status: 0 when
// both runs succeeded, else the failing run's.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "support.hpp"

namespace fs = std::filesystem;

// Markup that must stay text: a script, a closing tag of the elements an answer is shown
// in, and an <img> whose onerror would run if the answer were inserted as HTML. It ends
// with a parsable document so the item scores (the hostile text sits in raw_text).
constexpr const char* kHostileAnswer =
    "<script>window.__pwned=1</script></textarea></pre>"
    "<img src=x onerror=\"window.__pwned=2\"> {\"connections\": [[0, 1]]}";

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: browser-make-results OUT\n";
    return 2;
  }
  const fs::path out = argv[1];
  rar::test::FixtureDataset fixture;
  fs::create_directories(out);
  fs::copy(fixture.root(), out / "data", fs::copy_options::recursive);

  rar::test::FakeVlmServer server;
  // The second answer has nothing parsable: a parse_error line, for the status filter.
  server.script({{rar::test::FakeReply::kAnswer, kHostileAnswer},
                 {rar::test::FakeReply::kAnswer, "I cannot tell which parts connect."}});
  auto quoted = [](const fs::path& p) { return "'" + p.string() + "'"; };
  const std::string common =
      "--data " + quoted(out / "data") + " --work " + quoted(out / "work") + " -q run ";
  struct Run {
    const char* dir;
    std::string flags;
  } runs[] = {
      {"results-vlm",
       "--method zero-shot,rag-images --k 1 --rag-retriever thumbnail --rag-query overview "
       "--base-url " +
           server.base_url() +
           " --model fake-vlm --api-key-env '' --no-cache --concurrency 1 "
           "--progress plain"},
      {"results-offline", "--method chain,star,geometric --progress plain"},
  };
  for (const Run& r : runs) {
    auto result = rar::test::rar_eval(common + r.flags + " --out " + quoted(out / r.dir));
    std::cout << "browser-make-results: " << r.dir << ": exit " << result.exit_code << "\n"
              << result.out;
    if (result.exit_code != 0) return result.exit_code;
  }
  return 0;
}
