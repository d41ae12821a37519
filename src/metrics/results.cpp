#include "rar/results.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <fstream>
#include <iterator>

namespace rar {
namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

const json& field(const json& line, const char* key, const std::string& where) {
  auto it = line.find(key);
  if (it == line.end() || !it->is_string())
    throw DataError(fmt::format("{}: field '{}': expected a string", where, key));
  return *it;
}

EdgeSet read_edges(const json& list, const std::string& where) {
  if (!list.is_array()) throw DataError(where + ": field 'edges': expected a list of [i, j]");
  EdgeSet edges;
  for (std::size_t k = 0; k < list.size(); ++k) {
    const json& e = list[k];
    if (!e.is_array() || e.size() != 2 || !e[0].is_number_integer() || !e[1].is_number_integer())
      throw DataError(fmt::format("{}: field 'edges[{}]': expected [i, j] part ids", where, k));
    int a = e[0].get<int>(), b = e[1].get<int>();
    edges.emplace_back(std::min(a, b), std::max(a, b));
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  return edges;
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

std::string slurp(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw DataError(file.string() + ": cannot open results file");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

fs::path results_path(const fs::path& path) {
  std::error_code ec;
  return fs::is_directory(path, ec) ? path / "results.jsonl" : path;
}

}  // namespace

bool is_final_status(const std::string& status) {
  return status == "ok" || status == "parse_error" || status == "skipped";
}

ResultLine ResultLine::from_json(json line, const std::string& where) {
  ResultLine r;
  r.item = field(line, "item", where);
  r.config = field(line, "config", where);
  const std::string at = fmt::format("{} ({} {})", where, r.config, r.item);
  r.status = field(line, "status", at);
  r.method = line.contains("method") ? field(line, "method", at).get<std::string>() : r.config;
  if (auto k = line.find("k"); k != line.end() && !k->is_null()) {
    if (!k->is_number_integer()) throw DataError(at + ": field 'k': expected an integer");
    r.k = k->get<int>();
  }
  if (auto s = line.find("retrieval"); s != line.end() && s->is_string()) r.retrieval = *s;
  if (auto s = line.find("reason"); s != line.end() && s->is_string()) r.reason = *s;
  r.offline = line.value("offline", false);
  if (auto h = line.find("retrieval_hits"); h != line.end()) {
    r.retrieval_hits = read_hits(*h, at);
    r.has_retrieval_hits = true;
  }
  if (r.has_prediction()) {
    auto e = line.find("edges");
    if (e == line.end())
      throw DataError(at + ": field 'edges': missing on a " + r.status + " line");
    r.edges = read_edges(*e, at);
  }
  r.fields = std::move(line);
  return r;
}

const ResultLine* ResultsFile::find(const std::string& config, const std::string& item) const {
  auto it = lines.find({config, item});
  return it == lines.end() ? nullptr : &it->second;
}

void ResultsFile::add(ResultLine line) {
  if (std::find(configs.begin(), configs.end(), line.config) == configs.end())
    configs.push_back(line.config);
  auto key = std::make_pair(line.config, line.item);
  auto it = lines.find(key);
  if (it == lines.end())
    lines.emplace(std::move(key), std::move(line));
  else if (!it->second.is_final() || line.is_final())
    it->second = std::move(line);
}

double ResultsFile::wall_s() const {
  double sum = 0;
  for (const json& e : run_ends)
    if (auto w = e.find("wall_s"); w != e.end() && w->is_number()) sum += w->get<double>();
  return sum;
}

std::size_t ResultsFile::timed_runs() const {
  return static_cast<std::size_t>(
      std::count_if(run_ends.begin(), run_ends.end(), [](const json& e) {
        auto w = e.find("wall_s");
        return w != e.end() && w->is_number();
      }));
}

void ResultsFile::add(const ResultsFile& other) {
  runs.insert(runs.end(), other.runs.begin(), other.runs.end());
  run_ends.insert(run_ends.end(), other.run_ends.begin(), other.run_ends.end());
  for (const std::string& c : other.configs)
    if (std::find(configs.begin(), configs.end(), c) == configs.end()) configs.push_back(c);
  for (const auto& [key, line] : other.lines) add(line);
}

ResultsFile read_results(const fs::path& path) {
  ResultsFile out;
  const fs::path file = results_path(path);
  std::error_code ec;
  if (!fs::exists(file, ec)) return out;
  for_each_jsonl_line(slurp(file), file.string(), MalformedLines::kSkip,
                      [&](json& line, const std::string& where) {
                        if (!line.is_object()) {
                          spdlog::warn("{}: not a JSON object; ignored", where);
                          return;
                        }
                        const std::string type = line.value("type", "");
                        if (type == "run")
                          out.runs.push_back(std::move(line));
                        else if (type == "run_end")
                          out.run_ends.push_back(std::move(line));
                        else if (type == "item")
                          out.add(ResultLine::from_json(std::move(line), where));
                        else
                          spdlog::warn("{}: unknown line type '{}'; ignored", where, type);
                      });
  return out;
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
