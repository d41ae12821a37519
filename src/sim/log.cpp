// The episode log (JSON, deterministic) and the Table 7 style summary.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "rar/results.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"

namespace rar::sim {

namespace {

using nlohmann::ordered_json;

// Rounded to micrometres / microseconds: enough for inspection, and the printed form then
// does not depend on the last bits of a double.
double round6(double v) { return std::round(v * 1e6) / 1e6; }
ordered_json pose_json(const Pose2& p) { return {round6(p.x), round6(p.y), round6(p.yaw)}; }

}  // namespace

std::string episode_stem(const std::string& item_id) {
  std::string s = item_id;
  std::replace(s.begin(), s.end(), '/', '_');
  return s;
}

EpisodeLogSummary read_episode_log(const std::filesystem::path& file) {
  const nlohmann::json j = nlohmann::json::parse(read_file(file), nullptr, false);
  auto fail = [&](const std::string& field, const std::string& expected) {
    return DataError(fmt::format("{}: field '{}': expected {}", file.string(), field, expected));
  };
  if (j.is_discarded() || !j.is_object()) throw fail("(document)", "a JSON object");
  auto str = [&](const nlohmann::json& o, const char* key, const std::string& at) {
    auto it = o.find(key);
    if (it == o.end() || !it->is_string()) throw fail(at + key, "a string");
    return it->get<std::string>();
  };
  auto integer = [&](const nlohmann::json& o, const char* key, const std::string& at) {
    auto it = o.find(key);
    if (it == o.end() || !it->is_number_integer()) throw fail(at + key, "an integer");
    return it->get<int>();
  };
  auto boolean = [&](const nlohmann::json& o, const char* key, const std::string& at) {
    auto it = o.find(key);
    if (it == o.end() || !it->is_boolean()) throw fail(at + key, "true or false");
    return it->get<bool>();
  };
  EpisodeLogSummary out;
  out.item = str(j, "item", "");
  out.outcome = str(j, "outcome", "");
  out.stop_reason = str(j, "stop_reason", "");
  out.parts = integer(j, "parts", "");
  out.valid_placed = integer(j, "valid_placed", "");
  auto steps = j.find("steps");
  if (steps == j.end() || !steps->is_array()) throw fail("steps", "a list");
  for (std::size_t i = 0; i < steps->size(); ++i) {
    const nlohmann::json& s = (*steps)[i];
    const std::string at = fmt::format("steps[{}].", i);
    if (!s.is_object()) throw fail(at.substr(0, at.size() - 1), "an object");
    EpisodeLogSummary::Step step;
    step.step = integer(s, "step", at);
    step.part = integer(s, "part", at);
    step.valid = boolean(s, "valid", at);
    step.executed = boolean(s, "executed", at);
    step.chooser = str(s, "chooser", at);
    auto f = s.find("fixed_to");
    if (f == s.end() || !f->is_array()) throw fail(at + "fixed_to", "a list of part ids");
    for (const auto& p : *f) {
      if (!p.is_number_integer()) throw fail(at + "fixed_to", "a list of part ids");
      step.fixed_to.push_back(p.get<int>());
    }
    out.steps.push_back(std::move(step));
  }
  // The closed loop's questions (absent from plan logs and from logs written before them).
  if (auto qs = j.find("questions"); qs != j.end()) {
    if (!qs->is_array()) throw fail("questions", "a list");
    for (std::size_t i = 0; i < qs->size(); ++i) {
      const nlohmann::json& q = (*qs)[i];
      const std::string at = fmt::format("questions[{}].", i);
      if (!q.is_object()) throw fail(at.substr(0, at.size() - 1), "an object");
      Question question;
      question.step = integer(q, "step", at);
      question.outcome = str(q, "outcome", at);
      if (question.outcome != "part" && question.outcome != "done" && question.outcome != "error")
        throw fail(at + "outcome",
                   "\"part\", \"done\" or \"error\", not \"" + question.outcome + "\"");
      question.part = integer(q, "part", at);
      if (question.outcome == "part") question.valid = boolean(q, "valid", at);
      if (question.outcome == "error") question.error = str(q, "error", at);
      const std::string where = fmt::format("{}: questions[{}]", file.string(), i);
      auto request = q.find("request");
      if (request != q.end())
        if (auto r = RequestRecord::from_json(*request, where + ".request"))
          question.request = std::make_shared<const RequestRecord>(std::move(*r));
      auto answer = q.find("answer");
      if (answer == q.end()) throw fail(at + "answer", "an object");
      auto a = AnswerRecord::from_json(*answer, where + ".answer");
      if (!a) throw fail(at + "answer", "an answer's fields (model, usage, ...)");
      question.answer = std::make_shared<const AnswerRecord>(std::move(*a));
      out.questions.push_back(std::move(question));
    }
  }
  return out;
}

std::string episode_log_json(const Episode& ep) {
  ordered_json j;
  j["version"] = 1;
  j["item"] = ep.item;
  j["parts"] = ep.parts;
  j["plan_source"] = ep.plan_source;
  j["seed"] = ep.seed;
  j["outcome"] = ep.outcome;
  j["valid_placed"] = ep.valid_placed;
  j["first_invalid_step"] = ep.first_invalid_step;
  j["stop_reason"] = ep.stop_reason;
  j["actions_count"] = ep.action_count();
  j["path_length_m"] = round6(ep.path_length);
  j["sim_time_s"] = round6(ep.sim_time);
  j["sim_steps"] = ep.sim_steps;
  ordered_json steps = ordered_json::array();
  for (std::size_t i = 0; i < ep.steps.size(); ++i) {
    const StepRecord& s = ep.steps[i];
    steps.push_back(
        {{"step", i},
         {"part", s.part},
         {"valid", s.valid},
         {"executed", s.executed},
         {"fixed_to", s.fixed_to},
         {"placed_at", {round6(s.placed_at.x), round6(s.placed_at.y), round6(s.placed_at.z)}},
         {"chooser", s.chooser_raw}});
  }
  j["steps"] = steps;
  if (!ep.tree_steps.empty()) {  // a tree plan's joins
    ordered_json joins = ordered_json::array();
    for (const TreeStep& t : ep.tree_steps) {
      ordered_json o;
      o["joins"] = t.joins;
      o["places"] = t.places;
      o["valid"] = t.valid;
      o["why"] = t.why;
      joins.push_back(std::move(o));
    }
    j["tree_steps"] = joins;
  }
  ordered_json errors = ordered_json::array();
  for (const auto& e : ep.chooser_errors)
    errors.push_back({{"step", e.step}, {"error", e.error}, {"raw", e.raw}});
  j["chooser_errors"] = errors;
  if (!ep.questions.empty()) {
    // The same typed records as a results line, by their one writer.
    ordered_json questions = ordered_json::array();
    for (const Question& q : ep.questions) {
      ordered_json x{{"step", q.step}, {"outcome", q.outcome}, {"part", q.part}};
      if (q.outcome == "part") x["valid"] = q.valid;
      if (q.outcome == "error") x["error"] = q.error;
      if (q.request) x["request"] = ordered_json(q.request->to_json());
      if (q.answer) x["answer"] = ordered_json(q.answer->to_json());
      questions.push_back(std::move(x));
    }
    j["questions"] = questions;
  }
  ordered_json actions = ordered_json::array();
  for (const ActionRecord& a : ep.actions) {
    ordered_json x{{"kind", a.kind},
                   {"step", a.step},
                   {"part", a.part},
                   {"ok", a.ok},
                   {"start_time", round6(a.start_time)},
                   {"end_time", round6(a.end_time)},
                   {"start_pose", pose_json(a.start_pose)},
                   {"end_pose", pose_json(a.end_pose)},
                   {"path_length", round6(a.path_length)},
                   {"backoffs", a.backoffs}};
    if (!a.reason.empty()) x["reason"] = a.reason;
    actions.push_back(x);
  }
  j["actions"] = actions;
  return j.dump(1) + "\n";
}

std::string episode_table_markdown(const std::vector<Episode>& episodes) {
  std::string out =
      "| Item | Parts | Actions | Success | Valid placed | Path (m) | Sim time (s) | Wall (s) | "
      "Real-time factor |\n"
      "| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |\n";
  for (const Episode& e : episodes) {
    const std::string success = e.outcome == "success"   ? "Yes"
                                : e.outcome == "partial" ? "Partial"
                                                         : "No";
    out += fmt::format("| {} | {} | {} | {} | {} | {:.2f} | {:.1f} | {:.2f} | {:.0f}x |\n", e.item,
                       e.parts, e.action_count(), success, e.valid_placed, e.path_length,
                       e.sim_time, e.wall_time, e.real_time_factor());
  }
  return out;
}

}  // namespace rar::sim
