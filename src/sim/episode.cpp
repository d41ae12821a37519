// Plans (from the ground truth, a plan file or a results line), the episode loop and its
// log and table.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <deque>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "rar/metrics.hpp"
#include "rar/results.hpp"
#include "rar/sim.hpp"
#include "rar/tree.hpp"
#include "rar/util.hpp"

namespace rar::sim {

namespace {

using nlohmann::json;

std::vector<std::vector<int>> adjacency(int parts, const EdgeSet& edges) {
  std::vector<std::vector<int>> adj(parts);
  for (const auto& [a, b] : edges) {
    if (a < 0 || b < 0 || a >= parts || b >= parts || a == b) continue;
    adj[a].push_back(b);
    adj[b].push_back(a);
  }
  for (auto& n : adj) {
    std::sort(n.begin(), n.end());
    n.erase(std::unique(n.begin(), n.end()), n.end());
  }
  return adj;
}

void check_part(int part, const Item& item, const std::string& where) {
  if (part < 0 || part >= item.parts_ct)
    throw DataError(fmt::format("{}: item {}: part {} is outside 0..{}", where, item.id(), part,
                                item.parts_ct - 1));
}

EdgeSet edges_from_json(const json& j, const Item& item, const std::string& where) {
  if (!j.is_array())
    throw DataError(where + ": item " + item.id() + ": expected an array of [i, j]");
  EdgeSet out;
  for (const auto& e : j) {
    if (!e.is_array() || e.size() != 2 || !e[0].is_number_integer() || !e[1].is_number_integer())
      throw DataError(where + ": item " + item.id() + ": expected [i, j] integer pairs, got " +
                      e.dump());
    const int a = e[0].get<int>(), b = e[1].get<int>();
    check_part(a, item, where);
    check_part(b, item, where);
    if (a != b) out.push_back(make_edge(a, b));
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace

std::vector<int> assembly_order(int parts, const EdgeSet& connections) {
  const auto adj = adjacency(parts, connections);
  std::vector<bool> seen(parts, false);
  std::vector<int> order;
  while (static_cast<int>(order.size()) < parts) {
    int start = -1;
    for (int i = 0; i < parts; ++i)
      if (!seen[i] && (start < 0 || adj[i].size() > adj[start].size())) start = i;
    std::deque<int> queue{start};
    seen[start] = true;
    while (!queue.empty()) {
      const int p = queue.front();
      queue.pop_front();
      order.push_back(p);
      for (int q : adj[p])
        if (!seen[q]) seen[q] = true, queue.push_back(q);
    }
  }
  return order;
}

Plan ground_truth_plan(const Item& item) {
  return {assembly_order(item.parts_ct, item.connections), item.connections, "ground_truth"};
}

Plan plan_from_connections(const Item& item, const EdgeSet& predicted, std::string source) {
  return {assembly_order(item.parts_ct, predicted), predicted, std::move(source)};
}

Plan read_plan_file(const std::filesystem::path& path, const Item& item) {
  const std::string where = path.string();
  std::string text;
  try {
    text = read_file(path);
  } catch (const std::exception& e) {
    throw DataError(std::string("plan: ") + e.what());
  }
  Plan plan;
  plan.source = "file:" + path.filename().string();
  plan.connections = item.connections;
  const auto first = text.find_first_not_of(" \t\r\n");
  if (first != std::string::npos && text[first] == '{') {
    json j;
    try {
      j = json::parse(text);
    } catch (const json::exception& e) {  // parse_error, or out_of_range for 1e999
      throw DataError(where + ": not valid JSON: " + e.what());
    }
    if (!j.contains("order") || !j["order"].is_array())
      throw DataError(where + ": item " + item.id() +
                      ": field \"order\" must be an array of part ids");
    for (const auto& v : j["order"]) {
      if (!v.is_number_integer())
        throw DataError(where + ": item " + item.id() + ": field \"order\" holds " + v.dump() +
                        ", expected an integer part id");
      plan.order.push_back(v.get<int>());
    }
    if (j.contains("connections"))
      plan.connections = edges_from_json(j["connections"], item, where);
  } else {
    std::string cleaned = text;
    std::replace(cleaned.begin(), cleaned.end(), ',', ' ');
    std::istringstream in(cleaned);
    std::string tok;
    while (in >> tok) {
      std::size_t used = 0;
      int v = 0;
      try {
        v = std::stoi(tok, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != tok.size())
        throw DataError(where + ": item " + item.id() + ": \"" + tok + "\" is not a part id");
      plan.order.push_back(v);
    }
  }
  if (plan.order.empty()) throw DataError(where + ": item " + item.id() + ": the plan is empty");
  std::set<int> seen;
  for (int p : plan.order) {
    check_part(p, item, where);
    if (!seen.insert(p).second)
      throw DataError(
          fmt::format("{}: item {}: part {} appears twice in the plan", where, item.id(), p));
  }
  return plan;
}

namespace {

// The run config of a results file whose plans drive the robot.
std::string pick_config(const ResultsFile& results, const std::filesystem::path& path,
                        const std::string& wanted) {
  auto has = [&](const std::string& c) {
    return std::find(results.configs.begin(), results.configs.end(), c) != results.configs.end();
  };
  if (!wanted.empty() && has(wanted)) return wanted;
  if (wanted.empty() && results.configs.size() == 1) return results.configs.front();
  if (wanted.empty() && has("full-manual")) return "full-manual";
  std::string list;
  for (const std::string& c : results.configs) list += (list.empty() ? "" : ", ") + c;
  throw DataError(
      fmt::format("{}: {}; choose one with --run-config ({})", path.string(),
                  wanted.empty() ? "several run configs" : "no run config '" + wanted + "'",
                  list.empty() ? "none" : list));
}

}  // namespace

Plan plan_from_results(const std::filesystem::path& path, const Item& item,
                       const std::string& config) {
  // The one reader and scoring rule of `score`, `report` and the run's tables
  // (rar/results.hpp), so the robot replays the prediction they score: invalid pairs
  // dropped (and warned about), a failed line an error naming its status.
  const ResultsFile results = read_results(path);
  if (results.configs.empty()) throw DataError(path.string() + ": no line for item " + item.id());
  const std::string chosen = pick_config(results, path, config);
  const ResultLine* line = results.find(chosen, item.id());
  if (!line)
    throw DataError(fmt::format("{}: {}: no line for item {}", path.string(), chosen, item.id()));
  if (!status_rule(line->status).scores_entries)
    throw DataError(fmt::format("{}: {}: item {} has status {} ({}): no plan", path.string(),
                                chosen, item.id(), to_string(line->status), line->reason));
  const std::string source = results.plain_predictions
                                 ? "results:" + path.filename().string()
                                 : "results:" + path.filename().string() + ":" + chosen;
  if (line->is_tree()) {  // a tree run: the plan of the tree it is scored on
    const std::optional<TreeNode> tree = scored_tree(*line);
    if (!tree)
      throw DataError(
          fmt::format("{}: {}: item {} has no tree: no plan", path.string(), chosen, item.id()));
    return plan_from_tree(item, *tree, source);
  }
  return plan_from_connections(item, scored_prediction(*line, item).edges, source);
}

Choice PlanChooser::next(const SceneState&) {
  if (index_ >= order_.size()) return {-1, true, "plan done", ""};
  const int part = order_[index_++];
  return {part, false, fmt::format("plan[{}] = {}", index_ - 1, part), ""};
}

namespace {

// One pick-and-place cycle, as primitive actions appended to the episode.
class StepRunner {
 public:
  StepRunner(World& world, Controller& control, Episode& ep, FrameSink* frames)
      : world_(world), control_(control), ep_(ep), frames_(frames) {}

  // Returns false (with the reason in stop_reason) when the robot could not complete it.
  bool run(int step, int part, const std::vector<int>& attach_to, StepRecord& rec) {
    const Vec2 o = world_.config().assembly_centre;
    const double off = World::gripper_offset();

    // 1. to the cube, stopping short of it on its ray from the assembly centre.
    Point3 c = world_.cube_position(part);
    Vec2 ray = unit({c.x - o.x, c.y - o.y});
    const Vec2 approach{c.x - ray.x * (off + 0.015), c.y - ray.y * (off + 0.015)};
    if (!motion(step, part, "navigate_to_part", [&] {
          MotionResult r = control_.follow(control_.plan_path(here(), approach));
          if (r.ok) add(r, control_.face({c.x, c.y}));
          return r;
        }))
      return false;

    // 2. pick. Nudge forward once when it stopped just outside reach.
    ActionRecord pick = begin("pick", step, part);
    bool got = world_.grasp(part);
    if (!got) {
      const Point3 now = world_.cube_position(part);
      const double gap =
          std::hypot(now.x - world_.gripper_point().x, now.y - world_.gripper_point().y);
      MotionResult r = control_.face({now.x, now.y});
      pick.path_length += r.path_length;
      got = world_.grasp(part);
      if (!got) pick.reason = fmt::format("cube out of reach ({:.3f} m from the gripper)", gap);
    }
    finish(pick, got);
    if (!got) return false;

    // 3. carry: radially in to the slot, approached from outside.
    const Vec2 slot = world_.slot_position(part);
    ray = unit({slot.x - o.x, slot.y - o.y});
    const Vec2 drop{slot.x + ray.x * off, slot.y + ray.y * off};
    if (!motion(step, part, "navigate_to_assembly", [&] {
          MotionResult r = control_.follow(control_.plan_path(here(), drop));
          if (r.ok) add(r, control_.face(slot));
          return r;
        }))
      return false;

    // 4. place, fix to plan neighbours already in the assembly, back away.
    ActionRecord place = begin("place", step, part);
    rec.fixed_to = world_.release(attach_to);
    world_.step(24);  // let it settle (0.1 s)
    const MotionResult back = control_.reverse(0.25);
    place.path_length = back.path_length;
    place.backoffs = back.backoffs;
    const Point3 at = world_.cube_position(part);
    rec.placed_at = {at.x, at.y, at.z};
    if (!back.ok) place.reason = "reversing: " + back.reason;
    finish(place, back.ok);
    if (frames_)
      frames_->on_frame(world_, fmt::format("step {}: placed part {}", step, part), true);
    return back.ok;
  }

 private:
  static Vec2 unit(Vec2 v) {
    const double n = std::hypot(v.x, v.y);
    return n > 1e-9 ? Vec2{v.x / n, v.y / n} : Vec2{1, 0};
  }
  Vec2 here() const {
    const Pose2 p = world_.robot_pose();
    return {p.x, p.y};
  }
  static void add(MotionResult& total, const MotionResult& r) {
    total.path_length += r.path_length;
    total.duration += r.duration;
    total.backoffs += r.backoffs;
    if (!r.ok) total.ok = false, total.reason = r.reason;
  }
  ActionRecord begin(const std::string& kind, int step, int part) const {
    ActionRecord a;
    a.kind = kind;
    a.step = step;
    a.part = part;
    a.start_time = world_.time();
    a.start_pose = world_.robot_pose();
    return a;
  }
  void finish(ActionRecord& a, bool ok) {
    a.ok = ok;
    a.end_time = world_.time();
    a.end_pose = world_.robot_pose();
    ep_.path_length += a.path_length;
    if (!ok)
      ep_.stop_reason = fmt::format("step {}: {} part {}: {}", a.step, a.kind, a.part, a.reason);
    ep_.actions.push_back(a);
    if (frames_ && ok && a.kind != "place")
      frames_->on_frame(world_, fmt::format("step {}: {} part {}", a.step, a.kind, a.part),
                        a.kind == "pick");
  }
  template <class F>
  bool motion(int step, int part, const std::string& kind, F&& f) {
    ActionRecord a = begin(kind, step, part);
    const MotionResult r = f();
    a.path_length = r.path_length;
    a.backoffs = r.backoffs;
    a.reason = r.reason;
    finish(a, r.ok);
    return r.ok;
  }

  World& world_;
  Controller& control_;
  Episode& ep_;
  FrameSink* frames_;
};

}  // namespace

namespace {

double thread_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

}  // namespace

Episode run_episode(const Item& item, PartChooser& chooser, const EdgeSet& attach_edges,
                    std::string source, const EpisodeConfig& config, FrameSink* frames,
                    const std::function<std::string(int, const std::vector<int>&)>& validity) {
  if (item.parts_ct < 1) throw DataError("sim: item " + item.id() + " has no parts");
  const auto wall_start = std::chrono::steady_clock::now();
  const double cpu_start = thread_cpu_seconds();
  WorldConfig wc = config.world;
  wc.parts = item.parts_ct;
  World world(wc);
  Controller control(world, config.control);

  Episode ep;
  ep.item = item.id();
  ep.parts = item.parts_ct;
  ep.seed = wc.seed;
  ep.plan_source = std::move(source);
  const auto attach = adjacency(item.parts_ct, attach_edges);
  const auto truth = adjacency(item.parts_ct, item.connections);
  const int max_steps = config.max_steps > 0 ? config.max_steps : 2 * item.parts_ct + 5;

  SceneState scene;
  scene.world = &world;
  StepRunner runner(world, control, ep, frames);
  if (frames) frames->on_frame(world, "start", true);
  int asked = 0;
  while (static_cast<int>(scene.placed.size()) < item.parts_ct) {
    if (asked >= max_steps) {
      ep.stop_reason = fmt::format("step limit {} reached", max_steps);
      break;
    }
    ++asked;
    scene.step = static_cast<int>(ep.steps.size());
    const Choice choice = chooser.next(scene);
    // A model's answer is kept, typed, with what became of it.
    auto question = [&](const char* outcome, const std::string& error, bool valid) {
      if (choice.answer)
        ep.questions.push_back(
            {scene.step, outcome, choice.part, valid, error, choice.request, choice.answer});
    };
    if (choice.done) {
      question("done", "", false);
      ep.stop_reason = "chooser said done: " + choice.raw;
      break;
    }
    std::string error = choice.error;
    if (error.empty() && (choice.part < 0 || choice.part >= item.parts_ct))
      error = fmt::format("unknown part {}", choice.part);
    else if (error.empty() && world.is_placed(choice.part))
      error = fmt::format("part {} is already placed", choice.part);
    if (!error.empty()) {
      question("error", error, false);
      ep.chooser_errors.push_back({scene.step, choice.raw, error});
      continue;
    }
    StepRecord rec;
    rec.part = choice.part;
    rec.chooser_raw = choice.raw;
    std::string invalid_why;
    if (validity) {
      invalid_why = validity(rec.part, scene.placed);
      rec.valid = invalid_why.empty();
    } else {
      rec.valid =
          scene.placed.empty() || std::any_of(scene.placed.begin(), scene.placed.end(), [&](int q) {
            return std::binary_search(truth[rec.part].begin(), truth[rec.part].end(), q);
          });
    }
    question("part", "", rec.valid);
    std::vector<int> attach_to;
    for (int q : attach[rec.part])
      if (world.is_placed(q)) attach_to.push_back(q);
    rec.executed = runner.run(scene.step, rec.part, attach_to, rec);
    ep.steps.push_back(rec);
    if (!rec.executed) break;
    scene.placed.push_back(rec.part);
    if (!rec.valid && ep.first_invalid_step < 0) {
      ep.first_invalid_step = scene.step;
      if (config.stop_at_invalid) {
        ep.stop_reason =
            validity ? fmt::format("step {}: part {}: {}", scene.step, rec.part, invalid_why)
                     : fmt::format(
                           "step {}: part {} has no ground-truth connection to the "
                           "placed parts",
                           scene.step, rec.part);
        break;
      }
    }
  }
  for (const auto& s : ep.steps) {
    if (!s.executed || !s.valid) break;
    ++ep.valid_placed;
  }
  if (ep.valid_placed == item.parts_ct)
    ep.outcome = "success";
  else if (ep.valid_placed >= 2)
    ep.outcome = "partial";
  else
    ep.outcome = "failed";
  ep.sim_time = world.time();
  ep.sim_steps = world.steps();
  if (frames) frames->on_frame(world, "end: " + ep.outcome, true);
  ep.cpu_time = thread_cpu_seconds() - cpu_start;
  ep.wall_time =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return ep;
}

}  // namespace rar::sim

namespace rar::sim {

Episode run_plan(const Item& item, const Plan& plan, const EpisodeConfig& config,
                 FrameSink* frames) {
  PlanChooser chooser(plan.order);
  if (plan.tree_steps.empty())
    return run_episode(item, chooser, plan.connections, plan.source, config, frames);
  Episode ep = run_episode(item, chooser, plan.connections, plan.source, config, frames,
                           tree_validity(plan));
  ep.tree_steps = plan.tree_steps;
  return ep;
}

}  // namespace rar::sim
