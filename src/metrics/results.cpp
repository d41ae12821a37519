#include "rar/results.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <iterator>
#include <limits>
#include <mutex>
#include <set>

#include "rar/log.hpp"

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

// Typed access to one line's fields: every error names where the line was read, its
// config and item, and the field.
class Fields {
 public:
  Fields(const json& line, std::string at) : line_(line), at_(std::move(at)) {}

  [[noreturn]] void fail(const std::string& key, const std::string& expected) const {
    throw DataError(fmt::format("{}: field '{}': expected {}", at_, key, expected));
  }
  const json* find(const char* key) {
    seen_.insert(key);
    auto it = line_.find(key);
    return it == line_.end() || it->is_null() ? nullptr : &*it;
  }
  std::string str(const char* key, const std::string& fallback = "") {
    const json* v = find(key);
    if (!v) return fallback;
    if (!v->is_string()) fail(key, "a string");
    return v->get<std::string>();
  }
  std::string required_str(const char* key) {
    const json* v = find(key);
    if (!v || !v->is_string()) fail(key, "a string");
    return v->get<std::string>();
  }
  template <typename Int>
  std::optional<Int> integer(const char* key, Int min) {
    const json* v = find(key);
    if (!v) return std::nullopt;
    if (!v->is_number_integer() || v->get<long long>() < min)
      fail(key, fmt::format("an integer >= {}", min));
    return v->get<Int>();
  }
  std::optional<double> number(const char* key) {
    const json* v = find(key);
    if (!v) return std::nullopt;
    if (!v->is_number()) fail(key, "a number");
    return v->get<double>();
  }
  bool boolean(const char* key, bool fallback) {
    const json* v = find(key);
    if (!v) return fallback;
    if (!v->is_boolean()) fail(key, "true or false");
    return v->get<bool>();
  }
  // The fields not asked for, as a JSON object's text; "" when none.
  std::string rest() const {
    json out = json::object();
    for (auto it = line_.begin(); it != line_.end(); ++it)
      if (!seen_.count(it.key())) out[it.key()] = it.value();
    return out.empty() ? std::string() : out.dump();
  }
  const std::string& at() const { return at_; }

 private:
  const json& line_;
  std::string at_;
  std::set<std::string> seen_{"type"};
};

long part_id(const json& v, const std::string& at) {
  if (!v.is_number_integer())
    throw DataError(fmt::format("{}: expected an integer part id, got {}", at, v.dump()));
  return v.get<long>();
}

// [[i, j], ...] or [{"part1": i, "part2": j}, ...], as given.
std::vector<std::pair<long, long>> read_pairs(const json& list, const std::string& at) {
  if (!list.is_array()) throw DataError(at + ": expected a list of [i, j] pairs");
  std::vector<std::pair<long, long>> pairs;
  for (std::size_t k = 0; k < list.size(); ++k) {
    const json& c = list[k];
    const std::string here = fmt::format("{}[{}]", at, k);
    if (c.is_array() && c.size() == 2)
      pairs.emplace_back(part_id(c[0], here), part_id(c[1], here));
    else if (c.is_object() && c.contains("part1") && c.contains("part2"))
      pairs.emplace_back(part_id(c["part1"], here + ".part1"),
                         part_id(c["part2"], here + ".part2"));
    else
      throw DataError(here + ": expected [i, j] or {\"part1\": i, \"part2\": j}");
  }
  return pairs;
}

std::vector<RecordedHit> read_hits(const json& list, const std::string& where) {
  if (!list.is_array())
    throw DataError(where + ": field 'retrieval_hits': expected a list of {item, score, ...}");
  std::vector<RecordedHit> out;
  for (std::size_t k = 0; k < list.size(); ++k) {
    const json& h = list[k];
    const std::string at = fmt::format("{}: field 'retrieval_hits[{}]", where, k);
    if (!h.is_object()) throw DataError(at + "': expected an object");
    RecordedHit r;
    if (!h.contains("item") || !h["item"].is_string())
      throw DataError(at + ".item': expected a string");
    r.item = h["item"];
    if (!h.contains("score") || !(h["score"].is_number() || h["score"].is_null()))
      throw DataError(at + ".score': expected a number or null");
    if (h["score"].is_number()) r.score = h["score"].get<double>();
    if (auto d = h.find("distance"); d != h.end() && !d->is_null()) {
      if (!d->is_number()) throw DataError(at + ".distance': expected a number or null");
      r.distance = d->get<double>();
    }
    if (auto s = h.find("retriever"); s != h.end() && s->is_string()) r.retriever = *s;
    out.push_back(std::move(r));
  }
  return out;
}

json hits_json(const std::vector<RecordedHit>& hits) {
  json out = json::array();
  for (const RecordedHit& h : hits)
    out.push_back({{"item", h.item},
                   {"score", h.score ? json(*h.score) : json()},
                   {"distance", h.distance ? json(*h.distance) : json()},
                   {"retriever", h.retriever}});
  return out;
}

std::vector<PromptMessage> read_prompt(const json& list, const std::string& at) {
  if (!list.is_array()) throw DataError(at + ": field 'prompt': expected a list of messages");
  std::vector<PromptMessage> out;
  for (std::size_t i = 0; i < list.size(); ++i) {
    const json& m = list[i];
    const std::string here = fmt::format("{}: field 'prompt[{}]'", at, i);
    if (!m.is_object() || !m.contains("content") || !m["content"].is_array())
      throw DataError(here + ": expected {\"role\", \"content\": [...]}");
    PromptMessage msg;
    msg.role = m.value("role", "");
    for (const json& p : m["content"]) {
      if (p.is_object() && p.contains("image") && p["image"].is_string())
        msg.parts.push_back({"", p["image"].get<std::string>()});
      else if (p.is_object() && p.contains("text") && p["text"].is_string())
        msg.parts.push_back({p["text"].get<std::string>(), {}});
      else
        throw DataError(here + ": a content part is neither {\"text\"} nor {\"image\"}");
    }
    out.push_back(std::move(msg));
  }
  return out;
}

json prompt_json(const std::vector<PromptMessage>& prompt) {
  json out = json::array();
  for (const PromptMessage& m : prompt) {
    json parts = json::array();
    for (const PromptPart& p : m.parts)
      parts.push_back(p.is_image() ? json{{"image", p.image.string()}} : json{{"text", p.text}});
    out.push_back({{"role", m.role}, {"content", std::move(parts)}});
  }
  return out;
}

std::optional<RequestParams> read_params(const json* p, const std::string& at) {
  if (!p) return std::nullopt;
  if (!p->is_object()) throw DataError(at + ": field 'params': expected an object");
  Fields f(*p, at + ": params");
  RequestParams r;
  r.temperature = f.number("temperature").value_or(0);
  r.max_tokens = f.integer<int>("max_tokens", 0).value_or(0);
  r.top_p = f.number("top_p").value_or(1);
  r.seed = f.integer<long>("seed", std::numeric_limits<long>::min());
  r.json_schema = f.boolean("json_schema", true);
  r.stream = f.boolean("stream", false);
  r.reasoning_effort = f.str("reasoning_effort");
  return r;
}

json params_json(const RequestParams& p) {
  json j{{"temperature", p.temperature},
         {"max_tokens", p.max_tokens},
         {"top_p", p.top_p},
         {"seed", p.seed ? json(*p.seed) : json()},
         {"json_schema", p.json_schema},
         {"stream", p.stream}};
  if (!p.reasoning_effort.empty()) j["reasoning_effort"] = p.reasoning_effort;
  return j;
}

// The request fields, when the line has any of them.
std::optional<RequestRecord> read_request(Fields& f) {
  const json* images = f.find("images");
  const json* retrieved = f.find("retrieved");
  const json* hits = f.find("retrieval_hits");
  const json* prompt = f.find("prompt");
  if (!images && !retrieved && !hits && !prompt) return std::nullopt;
  RequestRecord r;
  if (images) {
    if (!images->is_number_integer() || images->get<long>() < 0)
      f.fail("images", "an integer >= 0");
    r.images = images->get<int>();
  }
  if (retrieved) {
    if (!retrieved->is_array()) f.fail("retrieved", "a list of item ids");
    for (const json& id : *retrieved) {
      if (!id.is_string()) f.fail("retrieved", "a list of item ids");
      r.retrieved.push_back(id.get<std::string>());
    }
  }
  if (hits) {
    r.retrieval_hits = read_hits(*hits, f.at());
    r.has_retrieval_hits = true;
  }
  if (prompt) r.prompt = read_prompt(*prompt, f.at());
  return r;
}

// The answer fields, when the line has any (a line whose request was never sent has none).
std::optional<AnswerRecord> read_answer(Fields& f) {
  AnswerRecord a;
  bool any = false;
  auto note = [&](auto v) {
    any |= static_cast<bool>(v);
    return v;
  };
  if (auto v = note(f.find("model")); v) a.model = f.str("model");
  if (auto v = note(f.find("served_model")); v) a.served_model = f.str("served_model");
  a.system_fingerprint = f.str("system_fingerprint");
  if (auto v = note(f.find("request_hash")); v) a.request_hash = f.str("request_hash");
  a.params = read_params(note(f.find("params")), f.at());
  if (const json* u = note(f.find("usage"))) {
    if (!u->is_object()) f.fail("usage", "an object");
    Fields uf(*u, f.at() + ": usage");
    a.usage.prompt_tokens = uf.integer<long>("prompt_tokens", 0).value_or(0);
    a.usage.cached_prompt_tokens = uf.integer<long>("cached_prompt_tokens", 0).value_or(0);
    a.usage.completion_tokens = uf.integer<long>("completion_tokens", 0).value_or(0);
    a.usage.reasoning_tokens = uf.integer<long>("reasoning_tokens", 0).value_or(0);
  }
  note(f.find("cost_usd"));
  a.cost_usd = f.number("cost_usd");
  if (auto v = note(f.number("latency_s"))) a.latency_s = *v;
  if (auto v = note(f.number("elapsed_s"))) a.elapsed_s = *v;
  a.cached = f.boolean("cached", false);
  a.batch = f.boolean("batch", false);
  a.batch_id = f.str("batch_id");
  if (auto v = note(f.integer<int>("attempts", 0))) a.attempts = *v;
  a.finish_reason = f.str("finish_reason");
  if (const json* t = note(f.find("raw_text"))) {
    if (!t->is_string()) f.fail("raw_text", "a string");
    a.raw_text = t->get<std::string>();
  }
  a.http_status = note(f.integer<int>("http_status", 0));
  a.parse_strategy = f.str("parse_strategy");
  any |= !a.parse_strategy.empty();
  if (const json* d = note(f.find("dropped"))) {
    if (!d->is_object()) f.fail("dropped", "an object");
    Fields df(*d, f.at() + ": dropped");
    a.dropped = DroppedEntries{df.integer<int>("out_of_range", 0).value_or(0),
                               df.integer<int>("self_loops", 0).value_or(0),
                               df.integer<int>("duplicates", 0).value_or(0),
                               df.integer<int>("malformed", 0).value_or(0)};
  }
  if (f.find("partial")) a.partial = f.boolean("partial", false);
  if (!any) return std::nullopt;
  return a;
}

json tree_check_json(const TreeCheckRecord& c) {
  return {{"valid", c.valid()},
          {"missing", c.missing},
          {"repeated", c.repeated},
          {"out_of_range", c.out_of_range},
          {"empty_nodes", c.empty_nodes}};
}

TreeCheckRecord read_tree_check(const json& c, const std::string& at) {
  const std::string where = at + ": field 'tree_check'";
  if (!c.is_object()) throw DataError(where + ": expected an object");
  TreeCheckRecord r;
  auto ids = [&](const char* key, auto& out) {
    auto it = c.find(key);
    if (it == c.end() || it->is_null()) return;
    if (!it->is_array()) throw DataError(fmt::format("{}.{}: expected a list of ids", where, key));
    for (const json& v : *it) {
      if (!v.is_number_integer())
        throw DataError(fmt::format("{}.{}: expected a list of ids", where, key));
      out.push_back(v.get<typename std::decay_t<decltype(out)>::value_type>());
    }
  };
  ids("missing", r.missing);
  ids("repeated", r.repeated);
  ids("out_of_range", r.out_of_range);
  if (auto it = c.find("empty_nodes"); it != c.end() && !it->is_null()) {
    if (!it->is_number_integer() || it->get<long>() < 0)
      throw DataError(where + ".empty_nodes: expected an integer >= 0");
    r.empty_nodes = it->get<int>();
  }
  return r;
}

json edges_json(const std::vector<std::pair<long, long>>& pairs) {
  json out = json::array();
  for (const auto& [a, b] : pairs) out.push_back({a, b});
  return out;
}

std::string slurp(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw DataError(file.string() + ": cannot open results file");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

fs::path results_path(const fs::path& path) {
  std::error_code ec;
  return fs::is_directory(path, ec) ? path / "results.jsonl" : path;
}

// A line's version; one newer than this binary reads is refused, so that no command
// misreads it and a resume never appends older lines to it. No version is version 1.
int read_version(Fields& f) {
  const int version = f.integer<int>("version", 1).value_or(1);
  if (version > kResultsFormatVersion)
    throw DataError(fmt::format(
        "{}: field 'version': {} is newer than this rar-eval reads (up to {}); read it with "
        "the rar-eval that wrote it, or a newer one",
        f.at(), version, kResultsFormatVersion));
  return version;
}

}  // namespace

const std::vector<StatusRule>& status_rules() {
  static const std::vector<StatusRule> rules{
      {Status::kOk, "ok", true, true},
      {Status::kParseError, "parse_error", true, false},
      {Status::kSkipped, "skipped", true, false},
      {Status::kTruncated, "truncated", false, true},
      {Status::kApiError, "api_error", false, false},
      {Status::kSetupError, "setup_error", false, false},
  };
  return rules;
}

const StatusRule& status_rule(Status s) { return status_rules()[static_cast<std::size_t>(s)]; }

const char* to_string(Status s) { return status_rule(s).name; }

std::optional<Status> parse_status(std::string_view name) {
  for (const StatusRule& r : status_rules())
    if (name == r.name) return r.status;
  return std::nullopt;
}

json RequestRecord::to_json() const {
  json j{{"images", images}, {"retrieved", retrieved}};
  if (has_retrieval_hits) j["retrieval_hits"] = hits_json(retrieval_hits);
  if (!prompt.empty()) j["prompt"] = prompt_json(prompt);
  return j;
}

std::optional<RequestRecord> RequestRecord::from_json(const json& fields,
                                                      const std::string& where) {
  if (!fields.is_object()) throw DataError(where + ": expected an object");
  Fields f(fields, where);
  return read_request(f);
}

json AnswerRecord::to_json() const {
  json j;
  j["model"] = model;
  j["served_model"] = served_model;
  if (!system_fingerprint.empty()) j["system_fingerprint"] = system_fingerprint;
  j["request_hash"] = request_hash;
  if (params) j["params"] = params_json(*params);
  j["usage"] = {{"prompt_tokens", usage.prompt_tokens},
                {"cached_prompt_tokens", usage.cached_prompt_tokens},
                {"completion_tokens", usage.completion_tokens}};
  if (usage.reasoning_tokens > 0) j["usage"]["reasoning_tokens"] = usage.reasoning_tokens;
  j["cost_usd"] = cost_usd ? json(*cost_usd) : json();
  j["latency_s"] = latency_s;
  j["elapsed_s"] = elapsed_s;
  j["cached"] = cached;
  if (batch) {
    j["batch"] = true;
    j["batch_id"] = batch_id;
  }
  j["attempts"] = attempts;
  j["finish_reason"] = finish_reason;
  if (raw_text) j["raw_text"] = *raw_text;
  if (http_status) j["http_status"] = *http_status;
  if (!parse_strategy.empty()) j["parse_strategy"] = parse_strategy;
  if (dropped)
    j["dropped"] = {{"out_of_range", dropped->out_of_range},
                    {"self_loops", dropped->self_loops},
                    {"duplicates", dropped->duplicates},
                    {"malformed", dropped->malformed}};
  if (partial) j["partial"] = *partial;
  return j;
}

std::optional<AnswerRecord> AnswerRecord::from_json(const json& fields, const std::string& where) {
  if (!fields.is_object()) throw DataError(where + ": expected an object");
  Fields f(fields, where);
  return read_answer(f);
}

ResultLine ResultLine::from_json(const json& line, const std::string& where) {
  ResultLine r;
  r.where = where;
  Fields head(line, where);
  r.item = head.required_str("item");
  r.config = head.required_str("config");
  Fields f(line, fmt::format("{} ({} {})", where, r.config, r.item));
  f.find("item");
  f.find("config");
  r.version = read_version(f);
  r.sample = f.integer<int>("sample", 0).value_or(0);
  const std::string status = f.required_str("status");
  const std::optional<Status> s = parse_status(status);
  if (!s) {
    std::string names;
    for (const StatusRule& rule : status_rules())
      names += std::string(names.empty() ? "" : ", ") + rule.name;
    f.fail("status", "one of " + names + ", not '" + status + "'");
  }
  r.status = *s;
  r.method = f.str("method", r.config);
  r.k = f.integer<int>("k", 0).value_or(0);
  r.retrieval = f.str("retrieval");
  r.category = f.str("category");
  r.parts_ct = f.integer<int>("parts_ct", 1).value_or(0);
  r.reason = f.str("reason");
  r.offline = f.boolean("offline", false);
  r.request = read_request(f);
  r.answer = read_answer(f);
  r.task = f.str("task", kConnectionsTask);
  if (r.task != kConnectionsTask && r.task != kTreeTask)
    f.fail("task", fmt::format("\"{}\" or \"{}\", not '{}'", kConnectionsTask, kTreeTask, r.task));
  if (r.is_tree()) {
    if (const json* t = f.find("tree")) {
      if (!t->is_array()) f.fail("tree", "a nested list of part ids, or null");
      r.tree = t->dump();
    }
    if (const json* c = f.find("tree_check")) r.tree_check = read_tree_check(*c, f.at());
    f.find("edges");  // a tree line holds none; tolerated
  } else if (const json* e = f.find("edges")) {
    r.entries = read_pairs(*e, f.at() + ": field 'edges'");
  } else if (status_rule(r.status).scores_entries) {
    throw DataError(f.at() + ": field 'edges': missing on a " + status + " line");
  }
  // "metrics" is never read (every reader rescores the entries): it stays among the
  // fields kept as they are, with any this binary does not know.
  r.extra = f.rest();
  return r;
}

json ResultLine::to_json() const {
  json j = extra.empty() ? json::object() : json::parse(extra);
  j.update({{"type", "item"}, {"version", version}, {"config", config}, {"item", item}});
  if (sample > 0) j["sample"] = sample;
  if (!category.empty()) j["category"] = category;
  if (parts_ct > 0) j["parts_ct"] = parts_ct;
  j["method"] = method;
  if (k > 0) j["k"] = k;
  if (!retrieval.empty()) j["retrieval"] = retrieval;
  if (offline) j["offline"] = true;
  if (request) j.update(request->to_json());
  if (answer) j.update(answer->to_json());
  j["status"] = to_string(status);
  j["reason"] = reason;
  if (is_tree()) {
    j["task"] = task;
    j["tree"] = tree ? json::parse(*tree) : json();
    if (tree_check) j["tree_check"] = tree_check_json(*tree_check);
  } else {
    j["edges"] = edges_json(entries);
  }
  if (score) {
    json m = item_metrics_json(*score);
    m.update({{"tp", score->tp}, {"fp", score->fp}, {"fn", score->fn}});
    j["metrics"] = std::move(m);
  }
  return j;
}

const std::string* scored_tree_text(const ResultLine& line) {
  if (!line.is_tree() || !status_rule(line.status).scores_entries || !line.tree) return nullptr;
  return &*line.tree;
}

Prediction scored_prediction(const ResultLine& line, const Item& item) {
  if (!status_rule(line.status).scores_entries) return Prediction{item.id(), {}};
  Prediction p = validate_prediction(RawPrediction{line.item, line.entries}, item.parts_ct);
  p.item = item.id();
  if (p.out_of_range + p.self_loops + p.duplicates > 0 && !line.where.empty()) {
    // Every command that scores the line passes here, some more than once: say it once.
    static std::mutex mu;
    static std::set<std::string> warned;
    std::lock_guard lock(mu);
    if (warned.insert(line.where + "\n" + line.config).second)
      rar::log::warn(
          "{} ({} {}): {} out-of-range, {} self-loop and {} duplicate pairs dropped before "
          "scoring (parts 0..{})",
          line.where, line.config, line.item, p.out_of_range, p.self_loops, p.duplicates,
          item.parts_ct - 1);
  }
  return p;
}

std::map<std::string, Prediction> config_predictions(const ResultsFile& results,
                                                     const std::string& config,
                                                     const std::vector<const Item*>& items) {
  std::map<std::string, Prediction> out;
  for (const Item* item : items)
    if (const ResultLine* l = results.find(config, item->id()))
      out[item->id()] = scored_prediction(*l, *item);
  return out;
}

const ResultLine* ResultsFile::find(const std::string& config, const std::string& item) const {
  auto it = lines.find({config, item});
  return it == lines.end() ? nullptr : &it->second;
}

const ResultLine* ResultsFile::find(const std::string& config, const std::string& item,
                                    int sample) const {
  if (sample == 0) return find(config, item);
  auto it = sample_lines.find({config, item, sample});
  return it == sample_lines.end() ? nullptr : &it->second;
}

int ResultsFile::samples(const std::string& config) const {
  int n = 0;
  for (const auto& [key, line] : lines)
    if (key.first == config) {
      n = 1;
      break;
    }
  for (const auto& [key, line] : sample_lines)
    if (std::get<0>(key) == config) n = std::max(n, std::get<2>(key) + 1);
  return n;
}

std::vector<std::map<std::string, Prediction>> config_sample_predictions(
    const ResultsFile& results, const std::string& config, const std::vector<const Item*>& items) {
  std::vector<std::map<std::string, Prediction>> out(
      static_cast<std::size_t>(std::max(1, results.samples(config))));
  for (std::size_t s = 0; s < out.size(); ++s)
    for (const Item* item : items)
      if (const ResultLine* l = results.find(config, item->id(), static_cast<int>(s)))
        out[s][item->id()] = scored_prediction(*l, *item);
  return out;
}

void ResultsFile::add(ResultLine line) {
  if (std::find(configs.begin(), configs.end(), line.config) == configs.end())
    configs.push_back(line.config);
  // The same rule for every sample, each in its own slot.
  auto put = [&](auto& map, auto key) {
    auto it = map.find(key);
    if (it == map.end())
      map.emplace(std::move(key), std::move(line));
    else if (!it->second.is_final() || line.is_final())
      it->second = std::move(line);
  };
  if (line.sample > 0)
    put(sample_lines, std::make_tuple(line.config, line.item, line.sample));
  else
    put(lines, std::make_pair(line.config, line.item));
}

RunRecord RunRecord::from_json(const json& line, const std::string& where) {
  RunRecord r;
  Fields f(line, where);
  r.version = read_version(f);
  r.started_at = f.str("started_at");
  r.fingerprint = f.str("fingerprint");
  if (const json* fps = f.find("fingerprints")) {
    if (!fps->is_object()) f.fail("fingerprints", "an object of config: {sha256, settings}");
    for (auto it = fps->begin(); it != fps->end(); ++it) {
      const json& v = it.value();
      if (!v.is_object() || !v.contains("settings") || !v["settings"].is_object())
        f.fail("fingerprints." + it.key(), "{\"sha256\", \"settings\": {...}}");
      r.fingerprints[it.key()] = {v.value("sha256", ""), v["settings"]};
    }
  }
  if (const json* c = f.find("configs")) {
    if (!c->is_array()) f.fail("configs", "a list of config ids");
    for (const json& id : *c) {
      if (!id.is_string()) f.fail("configs", "a list of config ids");
      r.configs.push_back(id.get<std::string>());
    }
  }
  r.items = f.integer<long>("items", 0).value_or(0);
  if (const json* c = f.find("config")) {
    if (!c->is_object()) f.fail("config", "an object of settings");
    r.config = *c;
  }
  return r;
}

json RunRecord::to_json() const {
  json fps = json::object();
  for (const auto& [id, fp] : fingerprints)
    fps[id] = {{"sha256", fp.sha256}, {"settings", fp.settings}};
  return {{"type", "run"},
          {"version", version},
          {"started_at", started_at},
          {"fingerprint", fingerprint},
          {"fingerprints", fps},
          {"configs", configs},
          {"items", items},
          {"config", config}};
}

RunEndRecord RunEndRecord::from_json(const json& line, const std::string& where) {
  RunEndRecord r;
  Fields f(line, where);
  r.version = read_version(f);
  r.started_at = f.str("started_at");
  r.finished_at = f.str("finished_at");
  r.wall_s = f.number("wall_s");
  r.lines = f.integer<long>("lines", 0).value_or(0);
  r.interrupted = f.boolean("interrupted", false);
  r.stopped_at_cost_cap = f.number("stopped_at_cost_cap");
  if (const json* rate = f.find("rate")) r.rate = *rate;
  return r;
}

json RunEndRecord::to_json() const {
  json j{{"type", "run_end"},          {"version", version}, {"started_at", started_at},
         {"finished_at", finished_at}, {"lines", lines},     {"interrupted", interrupted}};
  if (wall_s) j["wall_s"] = *wall_s;
  if (stopped_at_cost_cap) j["stopped_at_cost_cap"] = *stopped_at_cost_cap;
  if (!rate.is_null()) j["rate"] = rate;
  return j;
}

double ResultsFile::wall_s() const {
  double sum = 0;
  for (const RunEndRecord& e : run_ends) sum += e.wall_s.value_or(0);
  return sum;
}

std::size_t ResultsFile::timed_runs() const {
  return static_cast<std::size_t>(
      std::count_if(run_ends.begin(), run_ends.end(),
                    [](const RunEndRecord& e) { return e.wall_s.has_value(); }));
}

void ResultsFile::add(const ResultsFile& other) {
  runs.insert(runs.end(), other.runs.begin(), other.runs.end());
  run_ends.insert(run_ends.end(), other.run_ends.begin(), other.run_ends.end());
  for (const std::string& c : other.configs)
    if (std::find(configs.begin(), configs.end(), c) == configs.end()) configs.push_back(c);
  for (const auto& [key, line] : other.lines) add(line);
  for (const auto& [key, line] : other.sample_lines) add(line);
}

ResultsFile read_results(const fs::path& path, const std::string& label) {
  ResultsFile out;
  const fs::path file = results_path(path);
  std::error_code ec;
  if (!fs::exists(file, ec)) return out;
  if (!is_results_file(file)) {
    // A plain predictions file: the one predictions reader, each line an offline ok line.
    out.plain_predictions = true;
    const std::string stem = label.empty() ? run_dir_name(file) : label;
    for (RawPrediction& raw : read_predictions(file)) {
      ResultLine l;
      l.config = l.method = raw.config.empty() ? stem : raw.config;
      l.item = raw.item;
      l.offline = true;
      l.entries = std::move(raw.pairs);
      l.where = raw.where;
      out.add(std::move(l));
    }
    return out;
  }
  for_each_jsonl_line(slurp(file), file.string(), MalformedLines::kSkip,
                      [&](json& line, const std::string& where) {
                        if (!line.is_object()) {
                          rar::log::warn("{}: not a JSON object; ignored", where);
                          return;
                        }
                        const std::string type = line.value("type", "");
                        if (type == "run")
                          out.runs.push_back(RunRecord::from_json(line, where));
                        else if (type == "run_end")
                          out.run_ends.push_back(RunEndRecord::from_json(line, where));
                        else if (type == "item")
                          out.add(ResultLine::from_json(line, where));
                        else
                          rar::log::warn("{}: unknown line type '{}'; ignored", where, type);
                      });
  return out;
}

std::string run_dir_name(const fs::path& path) {
  std::error_code ec;
  const bool dir = fs::is_directory(path, ec);
  if (!dir && path.filename() != "results.jsonl") return path.stem().string();
  fs::path p = fs::weakly_canonical(fs::absolute(path), ec);
  if (ec) p = fs::absolute(path).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();  // a trailing separator
  return (dir ? p : p.parent_path()).filename().string();
}

bool is_results_file(const fs::path& path) {
  const fs::path file = results_path(path);
  std::string text;
  try {
    text = slurp(file);
  } catch (const std::exception&) {
    return false;
  }
  std::size_t start = text.find_first_not_of(" \t\r\n");
  if (start == std::string::npos) return false;
  std::size_t end = text.find('\n', start);
  json first =
      json::parse(text.substr(start, end == std::string::npos ? end : end - start), nullptr, false);
  return first.is_object() && first.contains("type") && first["type"].is_string();
}

}  // namespace rar
