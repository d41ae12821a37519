// The run settings table (rar/run_settings.hpp): every entry reaches its four forms (the
// CLI option, the --config key, the run line's typed `config`, the fingerprint), and a bad
// value or a broken prompt template is a usage error that leaves the results dir alone.
#include "rar/run_settings.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <set>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// A valid value of the entry in TOML, from its default (a shard has none: 0/1).
std::string toml_value(const RunSetting& e, RunSettings& s) {
  const json v = run_setting_json(e, s);
  if (e.type == SettingType::kShard) return "\"0/1\"";
  if (e.type == SettingType::kBool) return "true";
  return v.dump();  // numbers, strings and lists are TOML as JSON writes them
}

bool has_type(const RunSetting& e, const json& v) {
  switch (e.type) {
    case SettingType::kBool:
      return v.is_boolean();
    case SettingType::kInt:
      return v.is_number_integer();
    case SettingType::kReal:
      return v.is_number();
    case SettingType::kText:
    case SettingType::kPath:
      return v.is_string();
    case SettingType::kIntList:
      if (!v.is_array()) return false;
      for (const json& x : v)
        if (!x.is_number_integer()) return false;
      return true;
    case SettingType::kTextList:
      if (!v.is_array()) return false;
      for (const json& x : v)
        if (!x.is_string()) return false;
      return true;
    case SettingType::kShard:
      return v.is_null() ||
             (v.is_object() && v["index"].is_number_integer() && v["count"].is_number_integer());
  }
  return false;
}

bool shapes(const RunSetting& e, const MethodSpec& m) {
  switch (e.shapes) {
    case Shapes::kNone:
      return false;
    case Shapes::kVlm:
      return true;
    case Shapes::kExamples:
      return m.uses_example_retrieval;
    case Shapes::kTakesK:
      return m.takes_k;
    case Shapes::kTakesScope:
      return m.takes_scope;
  }
  return false;
}

const json* dotted(const json& j, const std::string& path) {
  const json* at = &j;
  std::size_t pos = 0;
  while (true) {
    std::size_t dot = path.find('.', pos);
    std::string key = path.substr(pos, dot == std::string::npos ? std::string::npos : dot - pos);
    if (!at->is_object() || !at->contains(key)) return nullptr;
    at = &(*at)[key];
    if (dot == std::string::npos) return at;
    pos = dot + 1;
  }
}

TEST(RunSettingsTable, EveryDefaultIsValidAndNamesAreUnique) {
  RunSettings s;
  EXPECT_NO_THROW(check_run_settings(s));
  std::set<std::string> names;
  for (const RunSetting& e : run_settings_table()) {
    EXPECT_TRUE(names.insert(e.name).second) << e.name;
    EXPECT_FALSE(e.help.empty()) << e.name;
    EXPECT_EQ(find_run_setting(e.name), &e);
    // The default given back as text is the default.
    RunSettings t;
    const json before = run_setting_json(e, t);
    if (e.type != SettingType::kBool) set_run_setting(e, run_setting_text(e, t), t);
    EXPECT_EQ(run_setting_json(e, t), before) << e.name;
  }
}

TEST(RunSettingsTable, EveryEntryReachesTheCliTheConfigFileTheRunLineAndTheFingerprint) {
  // 1. The CLI: `run --help` lists every flag.
  const auto help = test::rar_eval("run --help");
  ASSERT_EQ(help.exit_code, 0) << help.out;
  // `sim --closed-loop` takes the endpoint entries too.
  const auto sim_help = test::rar_eval("sim --help");
  ASSERT_EQ(sim_help.exit_code, 0) << sim_help.out;

  // 3. The run line's config, as `run` writes it (fake server, one item).
  test::FixtureDataset fixture;
  test::TempDir tmp;
  test::FakeVlmServer server;
  const fs::path out = tmp.path() / "out";
  const auto r = test::rar_eval(
      "--data '" + fixture.root().string() + "' --work '" + (tmp.path() / "work").string() +
      "' run --items Chair/tiny,Table/mini --method zero-shot --k 1,3 --shard 0/2 --base-url " +
      server.base_url() +
      " --model fake-vlm --api-key-env '' --progress plain --no-cache "
      "--out '" +
      out.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const ResultsFile res = read_results(out / "results.jsonl");
  ASSERT_EQ(res.runs.size(), 1u);
  const json& config = res.runs[0].config;
  EXPECT_EQ(config["k"], json::array({1, 3}));
  EXPECT_EQ(config["shard"], json({{"index", 0}, {"count", 2}}));
  EXPECT_EQ(config["method"], json::array({"zero-shot"}));
  EXPECT_EQ(config["dpi"], 100);

  // 4. The fingerprint: a config of every method, with CLIP example retrieval and a text
  // query so that every setting a config can hold is there.
  RunSettings defaults;
  MaterialOptions mo;
  mo.rag_retriever = "clip";
  mo.rag_query = "text";
  std::vector<RunConfig> configs;
  for (const MethodSpec& m : method_registry()) configs.push_back({MethodConfig{m.name}});
  const PromptSet prompts = PromptSet::load(fs::path(RAR_SOURCE_DIR) / "prompts");
  EndpointOptions endpoint = run_endpoint(defaults);
  endpoint.seed = 7;
  endpoint.reasoning_effort = "low";  // fingerprinted only when set
  const auto fingerprints = config_fingerprints(endpoint, mo, configs, prompts);

  std::set<std::string> fingerprinted;
  for (const RunSetting& e : run_settings_table()) {
    SCOPED_TRACE(e.name);
    EXPECT_NE(help.out.find(e.flag() + " "), std::string::npos);
    if (e.endpoint) EXPECT_NE(sim_help.out.find(e.flag() + " "), std::string::npos);
    // 2. The config file takes its key, and the value it holds is the one given.
    RunSettings s;
    const std::string toml = e.toml_key() + " = " + toml_value(e, s) + "\n";
    RunSettings applied;
    EXPECT_NO_THROW(apply_run_config_file(parse_run_config(toml, "t.toml"), "t.toml", {}, applied))
        << toml;
    if (e.type != SettingType::kBool && e.type != SettingType::kShard)
      EXPECT_EQ(run_setting_json(e, applied), run_setting_json(e, s)) << toml;
    // 3. The run line has the key, typed.
    ASSERT_TRUE(config.contains(e.name));
    EXPECT_TRUE(has_type(e, config[e.name])) << config[e.name].dump();
    EXPECT_TRUE(has_type(e, run_setting_json(e, s)));
    // 4. A setting that shapes requests is in the settings of every config it shapes, or
    // says why not.
    if (e.shapes == Shapes::kNone) {
      EXPECT_TRUE(e.fingerprint.empty());
      continue;
    }
    if (e.fingerprint.empty()) {
      EXPECT_FALSE(e.not_fingerprinted.empty());
      continue;
    }
    fingerprinted.insert(e.fingerprint.substr(0, e.fingerprint.find('.')));
    for (const RunConfig& c : configs) {
      const MethodSpec& m = *find_method(c.method.method);
      const json& settings = fingerprints.at(c.id());
      if (shapes(e, m))
        EXPECT_NE(dotted(settings, e.fingerprint), nullptr) << c.id() << ": " << settings.dump();
    }
  }
  // And the other way round: every setting of a fingerprint comes from an entry.
  for (const auto& [id, settings] : fingerprints)
    for (auto it = settings.begin(); it != settings.end(); ++it)
      EXPECT_TRUE(fingerprinted.count(it.key())) << id << ": " << it.key();
}

TEST(RunSettingsTable, ConfigFileValuesAreCheckedAndTheCommandLineWins) {
  RunSettings s;
  const RunConfigFile bad = parse_run_config("dpi = 5\n", "bad.toml");
  try {
    apply_run_config_file(bad, "bad.toml", {}, s);
    FAIL() << "dpi = 5 was accepted";
  } catch (const SettingError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.toml:1: dpi"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("36..600"), std::string::npos) << e.what();
  }
  const RunConfigFile good = parse_run_config("dpi = 150\nk = [1, 3]\n", "good.toml");
  apply_run_config_file(
      good, "good.toml", [](const RunSetting& e) { return e.name == "dpi"; }, s);
  EXPECT_EQ(s.dpi, 100);  // given on the command line
  EXPECT_EQ(s.ks, (std::vector<int>{1, 3}));
  EXPECT_THROW(apply_run_config_file(parse_run_config("k = true\n", "b.toml"), "b.toml", {}, s),
               SettingError);
  EXPECT_THROW(apply_run_config_file(parse_run_config("no-cache = 1\n", "b.toml"), "b.toml", {}, s),
               SettingError);
}

class RunSettingsCli : public ::testing::Test {
 protected:
  std::string args(const fs::path& out, const std::string& extra,
                   const std::string& items = "--items Chair/tiny,Table/mini ") const {
    return "--data '" + fixture.root().string() + "' --work '" + (tmp.path() / "work").string() +
           "' run " + items + "--method zero-shot,oracle --base-url " + server.base_url() +
           " --model fake-vlm --api-key-env '' --progress plain --no-cache --out '" + out.string() +
           "' " + extra;
  }
  test::FixtureDataset fixture;
  test::TempDir tmp;
  test::FakeVlmServer server;
};

struct BadValue {
  std::string args, flag;
};

TEST_F(RunSettingsCli, EveryProbedBadValueIsAUsageErrorThatWritesNothing) {
  const std::vector<BadValue> cases = {
      {"--dpi 5", "--dpi"},
      {"--max-retries -1", "--max-retries"},
      {"--timeout 0", "--timeout"},
      {"--timeout -1", "--timeout"},
      {"--connect-timeout -1", "--connect-timeout"},
      {"--backoff-initial -1", "--backoff-initial"},
      {"--rpm -5", "--rpm"},
      {"--image-max-side 0", "--image-max-side"},
      {"--max-tokens 0", "--max-tokens"},
      {"--temperature -7", "--temperature"},
      {"--items ''", "--items"},
  };
  int n = 0;
  for (const BadValue& c : cases) {
    SCOPED_TRACE(c.args);
    const fs::path out = tmp.path() / ("bad" + std::to_string(n++));
    const auto r = c.flag == "--items" ? test::rar_eval(args(out, c.args, ""))
                                       : test::rar_eval(args(out, c.args));
    EXPECT_EQ(r.exit_code, 2) << r.out;
    EXPECT_NE(r.out.find(c.flag), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("valid"), std::string::npos) << r.out;
    if (c.flag == "--items") EXPECT_NE(r.out.find("empty"), std::string::npos) << r.out;
    EXPECT_FALSE(fs::exists(out)) << r.out;
  }
  EXPECT_EQ(server.request_count(), 0);

  // Into a results dir that holds a run: it is left as it was (a typo does not poison it).
  const fs::path out = tmp.path() / "kept";
  ASSERT_EQ(test::rar_eval(args(out, "")).exit_code, 0);
  const std::string before = read_file(out / "results.jsonl");
  const auto r = test::rar_eval(args(out, "--dpi 5"));
  EXPECT_EQ(r.exit_code, 2) << r.out;
  EXPECT_EQ(read_file(out / "results.jsonl"), before);
  EXPECT_EQ(test::rar_eval(args(out, "")).exit_code, 0);  // and it still resumes

  // The same value from a --config file.
  const fs::path cfg = tmp.path() / "bad.toml";
  std::ofstream(cfg) << "temperature = -7\n";
  const auto f = test::rar_eval(args(tmp.path() / "cfg", "--config '" + cfg.string() + "'"));
  EXPECT_EQ(f.exit_code, 2) << f.out;
  EXPECT_NE(f.out.find("temperature"), std::string::npos) << f.out;
  EXPECT_NE(f.out.find("0..2"), std::string::npos) << f.out;
  EXPECT_FALSE(fs::exists(tmp.path() / "cfg"));
}

TEST_F(RunSettingsCli, ABrokenPromptTemplateIsAUsageErrorNamingIt) {
  const fs::path source = fs::path(RAR_SOURCE_DIR) / "prompts";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"system.txt", "{{#unclosed}} the parts"},
      {"baseline.txt", "A {{category}} called {{no_such_var}}"},
      {"oracle.txt", "{{no_such_var}}"},
  };
  int n = 0;
  for (const auto& [file, text] : cases) {
    SCOPED_TRACE(file);
    const fs::path dir = tmp.path() / ("prompts" + std::to_string(n));
    fs::copy(source, dir, fs::copy_options::recursive);
    std::ofstream(dir / file) << text << "\n";
    const fs::path out = tmp.path() / ("out" + std::to_string(n++));
    const auto r = test::rar_eval(args(out, "--prompts '" + dir.string() + "'"));
    EXPECT_EQ(r.exit_code, 2) << r.out;
    EXPECT_NE(r.out.find(file), std::string::npos) << r.out;
    EXPECT_FALSE(fs::exists(out)) << r.out;
  }
  EXPECT_EQ(server.request_count(), 0);
}

}  // namespace
}  // namespace rar
