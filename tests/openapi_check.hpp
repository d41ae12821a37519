// Validation of request bodies against OpenAI's published OpenAPI document, through
// tools/openapi-validate.py (python3-jsonschema): the document is $RAR_OPENAPI, else
// <source>/../shared/openai/openapi.yaml. A suite that validates fails in CI (CI=true) when
// the document is absent, and skips elsewhere.
#pragma once

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "support.hpp"

namespace rar::test {

inline std::filesystem::path openapi_document() {
  if (const char* env = std::getenv("RAR_OPENAPI"); env && *env) return env;
  return std::filesystem::path(RAR_SOURCE_DIR) / ".." / "shared" / "openai" / "openapi.yaml";
}

#define RAR_REQUIRE_OPENAPI(doc)                                                        \
  const auto doc = ::rar::test::openapi_document();                                     \
  if (!std::filesystem::is_regular_file(doc)) {                                         \
    if (::rar::test::in_ci()) FAIL() << "OpenAI's openapi.yaml missing in CI: " << doc; \
    GTEST_SKIP() << "no openapi.yaml (set RAR_OPENAPI): " << doc;                       \
  }

inline std::string shell_quoted(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

// Writes each body to dir/<stem>-N.json and validates them all against `schema` in one
// run of the tool ("--batch-lines" as schema: the files are Batch API input JSONL).
inline CommandResult validate_openapi(const std::string& schema,
                                      const std::vector<nlohmann::json>& bodies,
                                      const std::filesystem::path& dir, const std::string& stem) {
  std::filesystem::create_directories(dir);
  std::string files;
  for (std::size_t i = 0; i < bodies.size(); ++i) {
    std::filesystem::path f = dir / (stem + "-" + std::to_string(i) + ".json");
    std::ofstream(f) << bodies[i].dump();
    files += " " + shell_quoted(f);
  }
  return run_command(
      "python3 " +
      shell_quoted(std::filesystem::path(RAR_SOURCE_DIR) / "tools" / "openapi-validate.py") +
      " --openapi " + shell_quoted(openapi_document()) + " " + schema + files);
}

// Validates Batch API input files (each line's envelope and body).
inline CommandResult validate_batch_lines(const std::vector<std::filesystem::path>& files) {
  std::string args;
  for (const auto& f : files) args += " " + shell_quoted(f);
  return run_command(
      "python3 " +
      shell_quoted(std::filesystem::path(RAR_SOURCE_DIR) / "tools" / "openapi-validate.py") +
      " --openapi " + shell_quoted(openapi_document()) + " --batch-lines" + args);
}

}  // namespace rar::test
