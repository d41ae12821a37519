// The typed results record end to end: one file gives one verdict in every command (score,
// report, the run's tables, view, sim), a newer version is refused, and a resume is refused
// only for a config whose own settings changed. On the fixture dataset, against the fake
// server where a model is needed.
#include <gtest/gtest.h>

#include <fstream>

#include "fake_vlm_server.hpp"
#include "fixture_dataset.hpp"
#include "rar/methods.hpp"
#include "rar/results.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"
#include "support.hpp"

namespace rar {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

const char* kItems = "Chair/tiny,Chair/small,Table/mini,Table/low";

std::vector<json> all_lines(const fs::path& file) {
  std::vector<json> out;
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) out.push_back(json::parse(line));
  return out;
}

void write_lines(const fs::path& file, const std::vector<json>& lines) {
  std::string text;
  for (const json& l : lines) text += l.dump() + "\n";
  write_file_atomic(file, text);
}

// The macro F1 of `config` in a scores document (score --format json, summary.json).
double macro_f1(const json& scores, const std::string& method) {
  for (const json& m : scores.at("methods"))
    if (m.at("method") == method) return m.at("overall").at("f1").get<double>();
  ADD_FAILURE() << "no method " << method << " in " << scores.dump().substr(0, 400);
  return -1;
}

class ResultsRecordTest : public ::testing::Test {
 protected:
  std::string global() const {
    return "--data '" + fixture.root().string() + "' --work '" + work.string() + "' ";
  }
  std::string run_args(const fs::path& out, const std::string& extra) const {
    return global() + "run --items " + kItems + " --base-url " + server.base_url() +
           " --model fake-vlm --api-key-env RAR_RESULTS_RECORD_TEST_NO_KEY --progress plain "
           "--backoff-initial 0.01 --backoff-max 0.05 --cache '" +
           (tmp.path() / "cache.sqlite").string() + "' --out '" + out.string() + "' " + extra;
  }

  test::FixtureDataset fixture;
  test::TempDir tmp;
  fs::path work = tmp.path() / "work";
  test::FakeVlmServer server;
};

// A results line edited by hand (an out-of-range pair, a self loop, a duplicate and a
// reversed pair added to a real prediction) is cleaned by the one scoring rule, so score,
// report and the run's tables give one F1, which is the F1 of the prediction before the
// edit; the viewer shows the dropped counts; sim replays the cleaned prediction.
TEST_F(ResultsRecordTest, OneFileOneVerdictInEveryCommand) {
  const fs::path out = tmp.path() / "run";
  auto r = test::rar_eval(global() + "run --no-prepare --method chain --items " + kItems +
                          " --out '" + out.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const double before = macro_f1(json::parse(read_file(out / "summary.json")), "chain");

  std::vector<json> lines = all_lines(out / "results.jsonl");
  bool edited = false;
  for (json& l : lines)
    if (l.value("type", "") == "item" && l["item"] == "Chair/small") {
      ASSERT_EQ(l["edges"], json::parse("[[0,1],[1,2],[2,3]]"));
      l["edges"] = json::parse("[[0,1],[1,2],[2,3],[0,99],[3,3],[0,1],[2,1]]");
      edited = true;
    }
  ASSERT_TRUE(edited);
  write_lines(out / "results.jsonl", lines);

  auto s = test::rar_eval(global() + "score --floors none --format json --items " + kItems +
                          " -p chain='" + out.string() + "'");
  ASSERT_EQ(s.exit_code, 0) << s.out;
  const std::string score_json = s.out.substr(s.out.find('{'));
  EXPECT_DOUBLE_EQ(macro_f1(json::parse(score_json), "chain"), before) << s.out;
  EXPECT_NE(s.out.find("results.jsonl:"), std::string::npos) << "the cleaned line is named";
  EXPECT_NE(s.out.find("1 out-of-range, 1 self-loop and 2 duplicate pairs dropped"),
            std::string::npos)
      << s.out;

  const fs::path merged = tmp.path() / "merged";
  auto m =
      test::rar_eval(global() + "merge '" + out.string() + "' --out '" + merged.string() + "'");
  ASSERT_EQ(m.exit_code, 0) << m.out;
  EXPECT_DOUBLE_EQ(macro_f1(json::parse(read_file(merged / "summary.json")), "chain"), before);

  const fs::path report = tmp.path() / "report";
  auto rep = test::rar_eval(global() + "report --floors none --results '" + out.string() +
                            "' --out '" + report.string() + "'");
  ASSERT_EQ(rep.exit_code, 0) << rep.out;
  const json doc = json::parse(read_file(report / "report.json"));
  bool found = false;
  for (const json& method : doc.at("methods"))
    if (method.at("config") == "chain") {
      EXPECT_DOUBLE_EQ(method.at("overall").at("f1").get<double>(), before)
          << method.dump().substr(0, 400);
      found = true;
    }
  EXPECT_TRUE(found) << doc.dump().substr(0, 400);

  const fs::path site = tmp.path() / "site";
  auto v = test::rar_eval(global() + "view --floors none '" + out.string() + "' --out '" +
                          site.string() + "'");
  ASSERT_EQ(v.exit_code, 0) << v.out;
  std::string page;
  for (const auto& e : fs::recursive_directory_iterator(site))
    if (e.path().filename().string().find("Chair_small") != std::string::npos)
      page = read_file(e.path());
  ASSERT_FALSE(page.empty()) << "no item page for Chair/small";
  EXPECT_NE(page.find("1 out of range, 1 self-loops, 2 duplicates"), std::string::npos);

  auto sim = test::rar_eval(global() + "sim --item Chair/small --results '" + out.string() +
                            "' --out '" + (tmp.path() / "sim").string() + "'");
  EXPECT_EQ(sim.exit_code, 0) << sim.out;
  EXPECT_EQ(sim.out.find("outside"), std::string::npos) << sim.out;
}

// A line of a newer format is refused by every reader with the version named, and a run
// does not append to such a file.
TEST_F(ResultsRecordTest, NewerVersionsAreRefusedOlderOnesRead) {
  const fs::path out = tmp.path() / "run";
  ASSERT_EQ(test::rar_eval(global() + "run --no-prepare --method chain --items " + kItems +
                           " --out '" + out.string() + "'")
                .exit_code,
            0);
  std::vector<json> lines = all_lines(out / "results.jsonl");
  // Version 1 lines, and lines without a version (version 1), are read.
  for (json& l : lines)
    if (l.value("type", "") == "item") l.erase("version");
  write_lines(out / "results.jsonl", lines);
  EXPECT_EQ(read_results(out).lines.size(), 4u);
  for (json& l : lines) l["version"] = 999;
  write_lines(out / "results.jsonl", lines);
  const std::string before = read_file(out / "results.jsonl");
  for (const std::string& cmd :
       {"score --floors none -p '" + out.string() + "'",
        "report --floors none --results '" + out.string() + "' --out '" +
            (tmp.path() / "rep").string() + "'",
        "view --floors none '" + out.string() + "' --out '" + (tmp.path() / "site").string() + "'",
        "run --no-prepare --method chain --items " + std::string(kItems) + " --out '" +
            out.string() + "'"}) {
    auto r = test::rar_eval(global() + cmd);
    EXPECT_EQ(r.exit_code, 3) << cmd << "\n" << r.out;
    EXPECT_NE(r.out.find("'version': 999 is newer than this rar-eval reads (up to 1)"),
              std::string::npos)
        << cmd << "\n"
        << r.out;
  }
  EXPECT_EQ(read_file(out / "results.jsonl"), before) << "nothing was appended";
}

// A resume is refused only when a setting that shapes the config's own requests changed:
// editing a template the config never renders leaves it resumable; editing one it renders,
// or the temperature, is refused with the config and the setting named. A results file
// written before fingerprints were per config (its run line holds only the run-wide
// fingerprint) resumes, also when the run now has a method more.
TEST_F(ResultsRecordTest, FingerprintsArePerConfig) {
  const fs::path prompts = tmp.path() / "prompts";
  fs::create_directories(prompts);
  for (const auto& e : fs::directory_iterator(PromptSet::default_dir()))
    fs::copy_file(e.path(), prompts / e.path().filename());
  const fs::path out = tmp.path() / "run";
  const std::string zero = "--method zero-shot --prompts '" + prompts.string() + "' ";
  auto r = test::rar_eval(run_args(out, zero + "--limit 2"));
  ASSERT_EQ(r.exit_code, 0) << r.out;
  ResultsFile first = read_results(out);
  ASSERT_EQ(first.runs.size(), 1u);
  ASSERT_TRUE(first.runs[0].fingerprints.count("zero-shot")) << first.runs[0].to_json().dump();
  const ConfigFingerprintRecord& zero_fp = first.runs[0].fingerprints.at("zero-shot");
  EXPECT_EQ(zero_fp.settings["model"], "fake-vlm");
  EXPECT_EQ(zero_fp.sha256, settings_hex(zero_fp.settings));

  // A template zero-shot never sends: resumable, and the rest of the items are asked.
  std::ofstream(prompts / "full_manual.txt", std::ios::app) << "\nOne line more.\n";
  auto resumed = test::rar_eval(run_args(out, zero));
  EXPECT_EQ(resumed.exit_code, 0) << resumed.out;
  EXPECT_EQ(read_results(out).lines.size(), 4u);

  // The temperature, and a template it sends: refused, naming the config and the setting.
  auto hot = test::rar_eval(run_args(out, zero + "--temperature 0.5"));
  EXPECT_EQ(hot.exit_code, 3) << hot.out;
  EXPECT_NE(hot.out.find("config zero-shot was asked with other settings (temperature 0.0 -> "
                         "0.5)"),
            std::string::npos)
      << hot.out;
  std::ofstream(prompts / "system.txt", std::ios::app) << "\nBe brief.\n";
  auto edited = test::rar_eval(run_args(out, zero));
  EXPECT_EQ(edited.exit_code, 3) << edited.out;
  EXPECT_NE(edited.out.find("config zero-shot was asked with other settings (prompts"),
            std::string::npos)
      << edited.out;

  // An older results dir: only the run-wide fingerprint, of the default templates. It
  // resumes with a method more (the new configs are asked, the old lines kept).
  const fs::path old = tmp.path() / "old";
  ASSERT_EQ(test::rar_eval(run_args(old, "--method zero-shot --limit 2")).exit_code, 0);
  std::vector<json> lines = all_lines(old / "results.jsonl");
  for (json& l : lines)
    if (l.value("type", "") == "run") l.erase("fingerprints");
  write_lines(old / "results.jsonl", lines);
  const int asked = server.request_count();
  auto more = test::rar_eval(run_args(old, "--method zero-shot,oracle --limit 2 --no-cache"));
  EXPECT_EQ(more.exit_code, 0) << more.out;
  EXPECT_EQ(server.request_count(), asked + 2) << "only oracle's two pairs are asked";
  auto other = test::rar_eval(run_args(old, "--method zero-shot --limit 2 --top-p 0.5"));
  EXPECT_EQ(other.exit_code, 3) << "a legacy fingerprint still refuses other settings";
}

// A config's settings hold the digest of the templates it renders, and only those: the
// CLIP text query (clip_query.txt, from --prompts) is in the configs that retrieve examples
// by it, a method's own prompt file in its configs alone.
TEST(ConfigFingerprints, HoldTheTemplatesEachConfigRenders) {
  test::TempDir tmp;
  const fs::path dir = tmp.path() / "prompts";
  fs::create_directories(dir);
  for (const auto& e : fs::directory_iterator(PromptSet::default_dir()))
    fs::copy_file(e.path(), dir / e.path().filename());
  EndpointOptions endpoint;
  endpoint.model = "m";
  MaterialOptions text_query;
  text_query.rag_retriever = "thumbnail";
  text_query.rag_query = "text";
  MaterialOptions overview_query = text_query;
  overview_query.rag_query = "overview";
  const std::vector<RunConfig> configs = expand_run_configs(
      {"zero-shot", "full-manual", "rag-images"}, {1}, {RetrievalScope::kWithin});
  auto settings = [&](const MaterialOptions& mo) {
    return config_fingerprints(endpoint, mo, configs, PromptSet::load(dir));
  };
  const auto text0 = settings(text_query), overview0 = settings(overview_query);
  ASSERT_EQ(text0.size(), 3u);
  EXPECT_EQ(text0.at("zero-shot").count("rag_retriever"), 0u);
  EXPECT_EQ(text0.at("rag-images/k=1/within")["rag_retriever"], "thumbnail");

  std::ofstream(dir / "clip_query.txt", std::ios::app) << " {{name}}";
  const auto text1 = settings(text_query), overview1 = settings(overview_query);
  EXPECT_NE(text1.at("rag-images/k=1/within"), text0.at("rag-images/k=1/within"));
  EXPECT_EQ(overview1.at("rag-images/k=1/within"), overview0.at("rag-images/k=1/within"));
  EXPECT_EQ(text1.at("zero-shot"), text0.at("zero-shot"));
  EXPECT_EQ(text1.at("full-manual"), text0.at("full-manual"));

  std::ofstream(dir / "full_manual.txt", std::ios::app) << "\nMore.";
  const auto text2 = settings(text_query);
  EXPECT_NE(text2.at("full-manual"), text1.at("full-manual"));
  EXPECT_EQ(text2.at("zero-shot"), text1.at("zero-shot"));
  EXPECT_EQ(text2.at("rag-images/k=1/within"), text1.at("rag-images/k=1/within"));
}

// merge knows the whole split: a missing shard, a shard given twice and shards of another
// split are usage errors naming them; --allow-partial writes the tables with the missing
// shard's items counted as missing and names the absent shards in summary.json.
TEST_F(ResultsRecordTest, MergeKnowsTheWholeSplit) {
  auto shard = [&](const std::string& spec, const fs::path& out) {
    auto r = test::rar_eval(global() + "run --method chain --items " + kItems + " --shard " + spec +
                            " --out '" + out.string() + "'");
    ASSERT_EQ(r.exit_code, 0) << r.out;
  };
  const fs::path s0 = tmp.path() / "s0", s1 = tmp.path() / "s1", s2 = tmp.path() / "s2";
  shard("0/3", s0);
  shard("1/3", s1);
  shard("2/3", s2);
  auto merge = [&](const std::vector<fs::path>& in, const fs::path& out,
                   const std::string& extra = "") {
    std::string args = global() + "merge";
    for (const fs::path& p : in) args += " '" + p.string() + "'";
    return test::rar_eval(args + " --out '" + out.string() + "' " + extra);
  };
  auto lost = merge({s0, s2}, tmp.path() / "m1");
  EXPECT_EQ(lost.exit_code, 2) << lost.out;
  EXPECT_NE(lost.out.find("shard 1/3 is missing"), std::string::npos) << lost.out;
  EXPECT_FALSE(fs::exists(tmp.path() / "m1" / "tables.md"));

  fs::copy(s0, tmp.path() / "s0b", fs::copy_options::recursive);
  auto twice = merge({s0, tmp.path() / "s0b", s1, s2}, tmp.path() / "m2");
  EXPECT_EQ(twice.exit_code, 2) << twice.out;
  EXPECT_NE(twice.out.find("shard 0/3 is given twice"), std::string::npos) << twice.out;

  shard("0/2", tmp.path() / "half");
  auto other = merge({s0, s1, tmp.path() / "half"}, tmp.path() / "m3");
  EXPECT_EQ(other.exit_code, 2) << other.out;
  EXPECT_NE(other.out.find("shards of different splits"), std::string::npos) << other.out;

  auto partial = merge({s0, s2}, tmp.path() / "m4", "--allow-partial");
  ASSERT_EQ(partial.exit_code, 0) << partial.out;
  const json summary = json::parse(read_file(tmp.path() / "m4" / "summary.json"));
  EXPECT_EQ(summary["missing_shards"], json::parse(R"(["1/3"])"));
  ASSERT_EQ(summary["methods"].size(), 1u);
  // Dataset order of the 4 items: tiny, small, mini, low; shard 1 of 3 holds small.
  EXPECT_EQ(summary["methods"][0]["missing_items"], json::parse(R"(["Chair/small"])"));

  auto whole = merge({s0, s1, s2}, tmp.path() / "m5");
  ASSERT_EQ(whole.exit_code, 0) << whole.out;
  EXPECT_FALSE(
      json::parse(read_file(tmp.path() / "m5" / "summary.json")).contains("missing_shards"));
}

// The status table is the one rule: what each status is scored as and whether it is final.
TEST(StatusRules, OneRowPerStatusAndTheScoringRule) {
  ASSERT_EQ(status_rules().size(), 6u);
  for (const StatusRule& r : status_rules()) {
    EXPECT_EQ(parse_status(r.name), r.status);
    EXPECT_STREQ(to_string(r.status), r.name);
  }
  EXPECT_FALSE(parse_status("bogus"));
  EXPECT_FALSE(parse_status("cancelled"));  // never written
  Item item;
  item.category = "Chair";
  item.name = "x";
  item.parts_ct = 4;
  ResultLine line;
  line.item = item.id();
  line.config = "c";
  line.entries = {{1, 0}, {0, 1}, {0, 99}, {3, 3}, {2, 3}};
  for (const StatusRule& r : status_rules()) {
    line.status = r.status;
    const Prediction p = scored_prediction(line, item);
    if (r.scores_entries) {
      EXPECT_EQ(p.edges, (EdgeSet{{0, 1}, {2, 3}})) << r.name;
      EXPECT_EQ(p.duplicates, 1);
      EXPECT_EQ(p.out_of_range, 1);
      EXPECT_EQ(p.self_loops, 1);
    } else {
      EXPECT_TRUE(p.edges.empty()) << r.name;
    }
  }
  EXPECT_TRUE(status_rule(Status::kOk).scores_entries);
  EXPECT_TRUE(status_rule(Status::kTruncated).scores_entries);
  EXPECT_FALSE(status_rule(Status::kTruncated).final);
  EXPECT_TRUE(status_rule(Status::kParseError).final);
}

// A mistyped field is an error naming the file, line, config, item and field.
TEST(ResultLineRead, MistypedFieldsAreNamed) {
  const json base = json::parse(
      R"({"type":"item","config":"c","item":"A/x","status":"ok","edges":[],"parts_ct":3})");
  auto error = [&](const char* key, const json& value) {
    json l = base;
    l[key] = value;
    try {
      ResultLine::from_json(l, "f.jsonl:7");
    } catch (const DataError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error("status", "bogus").find("f.jsonl:7 (c A/x): field 'status': expected one of ok"),
            std::string::npos);
  EXPECT_NE(error("k", -3).find("field 'k': expected an integer >= 0"), std::string::npos);
  EXPECT_NE(error("parts_ct", "four").find("field 'parts_ct': expected an integer >= 1"),
            std::string::npos);
  EXPECT_NE(error("usage", 5).find("field 'usage'"), std::string::npos);
  // A round trip keeps every field, also those this binary does not know.
  json l = base;
  l["future_field"] = {{"a", 1}};
  l["served_model"] = "m-1";
  l["usage"] = {{"prompt_tokens", 10}, {"cached_prompt_tokens", 0}, {"completion_tokens", 2}};
  const ResultLine r = ResultLine::from_json(l, "f.jsonl:1");
  ASSERT_TRUE(r.answer);
  EXPECT_EQ(r.answer->served_model, "m-1");
  EXPECT_EQ(r.answer->usage.prompt_tokens, 10);
  const json back = r.to_json();
  EXPECT_EQ(back["future_field"], l["future_field"]);
  EXPECT_EQ(ResultLine::from_json(back, "again").to_json(), back);
}

}  // namespace
}  // namespace rar
