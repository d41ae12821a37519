// The episode log (JSON, deterministic) and the Table 7 style summary.
#include <fmt/format.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "rar/sim.hpp"

namespace rar::sim {

namespace {

using nlohmann::ordered_json;

// Rounded to micrometres / microseconds: enough for inspection, and the printed form then
// does not depend on the last bits of a double.
double round6(double v) { return std::round(v * 1e6) / 1e6; }
ordered_json pose_json(const Pose2& p) { return {round6(p.x), round6(p.y), round6(p.yaw)}; }

}  // namespace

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
  ordered_json errors = ordered_json::array();
  for (const auto& e : ep.chooser_errors)
    errors.push_back({{"step", e.step}, {"error", e.error}, {"raw", e.raw}});
  j["chooser_errors"] = errors;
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
