// The Retrieve-Reason-Act loop on a simulated Jetbot (the paper's Section "Robotic
// Execution", rebuilt on Bullet instead of Isaac Sim).
//
// A World is a 10 m x 10 m walled floor with an assembly area (a marked square at the
// centre), one 0.1 m cube per furniture part in a seeded storage layout, and a
// differential-drive Jetbot with a rigid-attachment gripper. The World owns every Bullet
// object it creates (like btCollisionWorld) and frees them in its destructor.
//
// Layout (all seeded, see docs/SIM.md): cube i stands on a storage ring (radius 2.6-3.4 m)
// at its own angle; the assembly slot of cube i is on a ring of radius 0.8 m at the same
// angle, so a carry is one radial drive. Between carries the robot travels on a transit
// ring (1.6 m) that keeps clear of both rings.
//
// Everything runs on a fixed step (default 1/240 s) and decides nothing from the wall clock,
// so the same item, plan and seed give the same episode log byte for byte.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "rar/dataset.hpp"

namespace rar {
struct TreeNode;  // rar/tree.hpp
}

namespace rar {
class VlmClient;      // rar/vlm.hpp
struct AnswerRecord;  // rar/results.hpp: what a results line records of an answer
struct RequestRecord;
}  // namespace rar

namespace rar::sim {

struct Vec2 {
  double x = 0, y = 0;
};
struct Point3 {
  double x = 0, y = 0, z = 0;
};
// The robot's pose: the midpoint of the driven-wheel axle on the floor, and its heading.
struct Pose2 {
  double x = 0, y = 0, yaw = 0;
};

// The Jetbot of Isaac Sim: wheel radius and the distance between the driven wheels (m).
inline constexpr double kWheelRadius = 0.03;
inline constexpr double kWheelBase = 0.1125;
inline constexpr double kCubeEdge = 0.1;

// Wheel angular speeds (rad/s, positive = rolling forward).
struct WheelSpeeds {
  double left = 0, right = 0;
};

// The differential-drive relation: body speed v (m/s) and yaw rate omega (rad/s, counter-
// clockwise) to wheel speeds, omega_R = (2v + omega L) / (2r), omega_L = (2v - omega L) / (2r).
WheelSpeeds wheel_speeds(double v, double omega, double r = kWheelRadius,
                         double wheel_base = kWheelBase);

struct WorldConfig {
  int parts = 1;                    // one cube per part, ids 0..parts-1
  unsigned seed = 1;                // storage layout
  double time_step = 1.0 / 240.0;   // s, fixed
  double workspace = 10.0;          // floor edge (m), walls around it
  Vec2 assembly_centre{0, 0};       // centre of the assembly square
  double assembly_half_size = 1.0;  // half edge of the marked square (m)
  double storage_radius_min = 2.6;  // storage ring, m from the assembly centre
  double storage_radius_max = 3.4;
  double slot_radius = 0.8;     // assembly slots
  double transit_radius = 1.6;  // travel between carries
  double max_speed = 0.4;       // |v| limit, m/s
  double max_turn_rate = 3.0;   // |omega| limit, rad/s
  double wheel_torque = 0.15;   // motor torque limit per wheel, N m
};

// The simulation. Not copyable; one per episode.
class World {
 public:
  explicit World(const WorldConfig& config);
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  const WorldConfig& config() const;
  int parts() const;

  // Advances n fixed steps.
  void step(int n = 1);
  double time() const;  // simulated seconds since construction
  long steps() const;

  // Commands body speed and yaw rate, clamped to the configured limits; the wheel motors
  // get wheel_speeds(v, omega). Returns the wheel targets set.
  WheelSpeeds drive(double v, double omega);
  WheelSpeeds wheel_targets() const;
  WheelSpeeds wheel_rates() const;  // measured from the bodies

  Pose2 robot_pose() const;    // perfect localization
  Vec2 gripper_point() const;  // where a held cube's centre sits, in front of the robot
  // Distance from the axle midpoint to the gripper point.
  static double gripper_offset();

  Point3 cube_position(int part) const;
  double cube_yaw(int part) const;
  Vec2 storage_position(int part) const;  // where the layout put the cube
  Vec2 slot_position(int part) const;     // where it goes in the assembly

  // True when the cube lies within reach in front of the gripper.
  bool in_reach(int part) const;
  // Attaches the cube by a fixed constraint made from the current relative pose; false
  // (and nothing changes) when the hand is full, the cube is placed or out of reach.
  bool grasp(int part);
  int held() const;  // -1 when the hand is empty
  // Puts the held cube down where it is and fixes it to each placed cube in attach_to.
  // Returns the parts it was fixed to. No-op returning {} when the hand is empty.
  std::vector<int> release(const std::vector<int>& attach_to);
  bool is_placed(int part) const;
  bool is_fixed_to(int a, int b) const;

  // What there is to draw: every moving body as a box (wheels and caster by their bounds).
  struct BoxView {
    enum Kind { kCube, kChassis, kWheel, kCaster } kind = kCube;
    int part = -1;          // the cube's part id; -1 for robot bodies
    float transform[16]{};  // column-major (OpenGL) pose of the box centre
    Point3 half_extents;
  };
  std::vector<BoxView> boxes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The colour of a part's cube: hues evenly spaced around the HSV circle (S 0.75, V 0.95).
struct Rgb {
  unsigned char r = 0, g = 0, b = 0;
};
Rgb part_colour(int part, int parts);

// ---- control -------------------------------------------------------------------------

struct ControllerConfig {
  double goal_tolerance = 0.02;      // m, final waypoint
  double waypoint_tolerance = 0.10;  // m, intermediate waypoints
  double heading_tolerance = 0.02;   // rad, for face()
  double slow_radius = 0.35;         // m: speed falls linearly inside it
  double min_speed = 0.04;           // m/s near the goal
  double turn_in_place = 0.5;        // rad: larger heading errors turn on the spot first
  double stuck_time = 2.0;           // s without 1 cm of progress: back off
  double backoff_time = 0.8;         // s of reversing
  double time_limit = 60.0;          // s per action
  double accel = 1.5;                // m/s^2 ramp on v
  double turn_accel = 12.0;          // rad/s^2 ramp on omega
};

struct MotionResult {
  bool ok = false;
  std::string reason;      // why it failed ("time limit", ...)
  double path_length = 0;  // m travelled by the axle midpoint
  double duration = 0;     // simulated s
  int backoffs = 0;
};

// Navigation: turn to face, drive with heading correction, slow near the goal, back off
// when stuck, give up at the time limit. The robot is stopped on return.
class Controller {
 public:
  Controller(World& world, const ControllerConfig& config);
  MotionResult drive_to(Vec2 goal);
  MotionResult follow(const std::vector<Vec2>& waypoints);  // loose, then tight at the end
  MotionResult face(Vec2 point);
  MotionResult reverse(double distance);  // straight back
  // A collision-free path in the ring layout: radial out to the transit ring, along it,
  // then radial to the goal (direct when both lie on one ray).
  std::vector<Vec2> plan_path(Vec2 from, Vec2 to) const;

 private:
  MotionResult drive(Vec2 goal, double tolerance, bool slow_down);
  void command(double v, double omega);
  void stop(MotionResult& r);
  void advance(MotionResult& r);
  World& world_;
  ControllerConfig cfg_;
  double v_ = 0, omega_ = 0;  // ramped command
};

// ---- plans and episodes --------------------------------------------------------------

// An ordered list of parts to place, plus the connections the plan believes in (the
// placed cube is fixed to those of its plan neighbours already placed).
// One join of a plan built from an assembly tree (plan_from_tree): an inner node, children
// before parents. It places its leaf children and joins them with the sub-assemblies its
// inner children built; it is valid when every part it joins is already placed in its
// sub-assembly: its inner children's joins were valid and each leaf child is a part of the
// item not placed before (a repeated or out-of-range part makes it invalid).
struct TreeStep {
  std::vector<long> joins;  // the parts of the sub-assembly it makes, sorted
  std::vector<int> places;  // its leaf children placed now, in order
  bool valid = false;
  std::string why;  // why not; "" when valid
};

struct Plan {
  std::vector<int> order;
  EdgeSet connections;
  std::string source;  // "ground_truth", "file:...", "results:..."
  // A tree plan's joins in order (empty for any other plan): each part's step is valid
  // when its join is (tree_validity), not by the ground-truth connections.
  std::vector<TreeStep> tree_steps;
};

// The plan of an assembly tree: its joins children before parents (post-order, a node's
// inner children in the tree's order before its leaves), the parts in the order the joins
// place them, each join's members attached to its first member (plan connections).
Plan plan_from_tree(const Item& item, const TreeNode& tree, std::string source);
// A tree plan's validity rule for run_episode: a part's step is valid when its join is;
// the message says which join and why not.
std::function<std::string(int part, const std::vector<int>& placed)> tree_validity(
    const Plan& plan);

// The order rule for a connection set: start at the part with the most connections (lowest
// id on ties), then breadth first, neighbours in increasing id; when the component is
// exhausted, start again from the best remaining part. Every part appears once.
std::vector<int> assembly_order(int parts, const EdgeSet& connections);

Plan ground_truth_plan(const Item& item);
Plan plan_from_connections(const Item& item, const EdgeSet& predicted, std::string source);
// A plan file: either JSON {"order": [...], "connections": [[i, j], ...]} (connections
// optional) or whitespace/comma separated part ids. Without connections the ground truth
// is used for attachment. Throws DataError naming file and field.
Plan read_plan_file(const std::filesystem::path& path, const Item& item);
// The predicted connections of `item` become the plan (plan_from_connections). `path` is a
// predictions JSONL (read as `rar-eval score` reads it) or a run's results.jsonl or its
// directory (read by rar::read_results): there `config` picks the run config; empty means
// the only one, else full-manual (the paper's method for robot execution). Throws
// DataError naming the file, the item and what is missing.
Plan plan_from_results(const std::filesystem::path& path, const Item& item,
                       const std::string& config = "");

// What a chooser sees before each step.
struct SceneState {
  const World* world = nullptr;
  std::vector<int> placed;  // in placement order
  int step = 0;             // 0-based step about to happen
};

// The chooser's answer: a part, or done. An answer naming an unknown or placed part is
// recorded as an error and the loop asks again.
struct Choice {
  int part = -1;
  bool done = false;
  std::string raw;    // model text or plan description, logged
  std::string error;  // set by the chooser when it could not produce an answer
  // How parse_next_part read the reply ("strict", "fenced", "balanced", "partial", "none",
  // as results lines write it); "" when no reply was parsed.
  std::string parse_strategy;
  // The closed loop's question as a results line records it (rar/results.hpp: the same
  // typed records, written by their one to_json); null for a plan.
  std::shared_ptr<const RequestRecord> request;
  std::shared_ptr<const AnswerRecord> answer;
};

// Picks the next part: the open loop reads a plan, the closed loop asks a VLM.
class PartChooser {
 public:
  virtual ~PartChooser() = default;
  virtual Choice next(const SceneState& scene) = 0;
};

// The open loop: returns the plan's parts in order, then done.
class PlanChooser : public PartChooser {
 public:
  explicit PlanChooser(std::vector<int> order) : order_(std::move(order)) {}
  Choice next(const SceneState& scene) override;

 private:
  std::vector<int> order_;
  std::size_t index_ = 0;
};

struct ActionRecord {
  std::string kind;  // navigate_to_part, pick, navigate_to_assembly, place
  int step = 0;
  int part = -1;
  bool ok = false;
  std::string reason;
  double start_time = 0, end_time = 0;
  Pose2 start_pose, end_pose;
  double path_length = 0;
  int backoffs = 0;
};

struct StepRecord {
  int part = -1;
  bool valid = false;         // has a ground-truth connection to an already placed part
  bool executed = false;      // the robot completed pick and place
  std::vector<int> fixed_to;  // parts it was attached to
  Point3 placed_at;
  std::string chooser_raw;
};

struct ChooserError {
  int step = 0;
  std::string raw;
  std::string error;
};

// One question a model chooser (the closed loop) was asked, in the order asked, and what
// became of its answer: the episode log's "questions".
struct Question {
  int step = 0;         // the 0-based step it was asked for
  std::string outcome;  // "part" (the part became step `step`), "done" or "error"
  int part = -1;        // the part the answer named; -1 when none
  bool valid = false;   // outcome "part": it connects to a part placed before (ground truth)
  std::string error;    // outcome "error": why the answer was not taken
  std::shared_ptr<const RequestRecord> request;  // what was sent
  std::shared_ptr<const AnswerRecord> answer;    // what came back (never null in a log)
};

struct Episode {
  std::string item;
  int parts = 0;
  std::string plan_source;
  unsigned seed = 0;
  std::string outcome;          // success | partial | failed
  int valid_placed = 0;         // validly placed parts before the first invalid step or failure
  int first_invalid_step = -1;  // -1 when none
  std::string stop_reason;
  std::vector<StepRecord> steps;
  std::vector<ActionRecord> actions;
  std::vector<ChooserError> chooser_errors;
  // Every question a model chooser was asked, with its typed answer; empty for a plan.
  std::vector<Question> questions;
  std::vector<TreeStep> tree_steps;  // a tree plan's joins ("tree_steps" of the log)
  double path_length = 0;
  double sim_time = 0;
  long sim_steps = 0;
  // Not in the log: the only nondeterministic figures. cpu_time is this thread's CPU
  // time, which a loaded machine inflates far less than wall time.
  double wall_time = 0;
  double cpu_time = 0;
  double real_time_factor() const { return wall_time > 0 ? sim_time / wall_time : 0; }
  double cpu_real_time_factor() const { return cpu_time > 0 ? sim_time / cpu_time : 0; }
  // Pick-and-place cycles asked for (a step per chosen part) plus chooser errors: the
  // "Actions" column of the paper's Table 7.
  int action_count() const { return static_cast<int>(steps.size() + chooser_errors.size()); }
};

// Called after every completed action (and once at the start) for frames and screenshots.
class FrameSink {
 public:
  virtual ~FrameSink() = default;
  virtual void on_frame(const World& world, const std::string& label, bool key) = 0;
};

struct EpisodeConfig {
  WorldConfig world;  // parts is set from the item
  ControllerConfig control;
  int max_steps = 0;  // 0: 2 * parts + 5
  bool stop_at_invalid = true;
};

// Runs one episode: before each step asks the chooser, then navigates, picks, carries and
// places. A placed cube is fixed to its neighbours in attach_edges that are already placed.
// Never throws on a bad choice; throws DataError only for an item with no parts.
// `validity` says why a step placing `part` after `placed` is invalid ("" when valid);
// none: the ground-truth rule (a connection to a placed part).
Episode run_episode(
    const Item& item, PartChooser& chooser, const EdgeSet& attach_edges, std::string source,
    const EpisodeConfig& config, FrameSink* frames = nullptr,
    const std::function<std::string(int part, const std::vector<int>& placed)>& validity = {});

// The open loop: the plan's order, attached by the plan's connections (a tree plan's
// steps judged by its joins, which the episode keeps in tree_steps).
Episode run_plan(const Item& item, const Plan& plan, const EpisodeConfig& config,
                 FrameSink* frames = nullptr);

// The episode log as JSON text (version field, every action with poses and times). A plan's
// holds nothing that depends on the wall clock, so equal episodes give equal bytes; the
// closed loop's questions carry their answers' latency and elapsed time.
std::string episode_log_json(const Episode& episode);

// An episode log read back (the reader of episode_log_json's format): what `rar-eval view`
// shows of it. Throws rar::DataError naming the file and the field.
struct EpisodeLogSummary {
  struct Step {
    int step = 0, part = -1;
    bool valid = false, executed = false;
    std::vector<int> fixed_to;
    std::string chooser;
  };
  std::string item, outcome, stop_reason;
  int parts = 0, valid_placed = 0;
  std::vector<Step> steps;
  // The closed loop's questions, their request and answer read by RequestRecord and
  // AnswerRecord::from_json; empty for a plan and for a log written before they were
  // recorded.
  std::vector<Question> questions;
};
EpisodeLogSummary read_episode_log(const std::filesystem::path& file);

// The file stem of an item's episode files (Category/name -> Category_name): its log
// STEM.episode.json and contact sheet STEM.contact.png, as `rar-eval sim` writes them into
// its --out and `rar-eval view` finds them.
std::string episode_stem(const std::string& item_id);

// The paper's Table 7 (Item, Parts, Actions, Success) as Markdown, plus path, sim time,
// wall time and real-time factor.
std::string episode_table_markdown(const std::vector<Episode>& episodes);

// ---- rendering (OSMesa and OpenCV, in the plugin librar_render.so) ---------------------

// Draws the scene from a fixed oblique camera over the workspace: floor, walls, the marked
// assembly square, the robot and the coloured cubes with their number on every face, plus
// the number beside each cube in screen space (legible at any size) and a caption.
class SceneRenderer {
 public:
  // Loads librar_render.so (rar::plugin::LoadError when it cannot); throws
  // std::runtime_error when no GL context exists.
  SceneRenderer(int width = 1024, int height = 1024);
  ~SceneRenderer();
  SceneRenderer(const SceneRenderer&) = delete;
  SceneRenderer& operator=(const SceneRenderer&) = delete;
  std::string render_png(const World& world, const std::string& caption);

 private:
  friend class FrameRecorder;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A FrameSink that writes every frame as <dir>/frame-NNNNN.png (dir may be empty: keep key
// frames only) and lays the key frames out in a contact sheet.
class FrameRecorder : public FrameSink {
 public:
  explicit FrameRecorder(std::filesystem::path dir, int width = 1024, int height = 1024);
  ~FrameRecorder() override;
  void on_frame(const World& world, const std::string& label, bool key) override;
  int frames_written() const;
  // A grid of at most max_tiles key frames, evenly chosen, first and last always kept.
  void write_contact_sheet(const std::filesystem::path& png, int max_tiles = 12) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// ---- closed loop (the paper's Reason-Act loop through rar::VlmClient) -----------------

// Reads a model reply: {"next_part": K} (K an integer, "K" or "part_K") or {"done": true},
// found by rar::parse_object_answer (parse.hpp: strict, fenced, balanced, or the members a
// cut reply completed), whose strategy it records in parse_strategy. A reply that cannot be
// read comes back with `error` set, never as an exception.
Choice parse_next_part(const std::string& text);

struct ClosedLoopMaterial {
  std::filesystem::path prompt_file;  // prompts/sim_next_part.txt
  // The answer's JSON schema (prompts/sim_next_part_format.json: the next part's id, or
  // done), sent as response_format as every method sends its own unless --no-json-schema;
  // empty = none.
  std::filesystem::path response_format_file;
  std::vector<std::filesystem::path> manual_pages;  // the retrieved manual, in page order
  std::filesystem::path parts_overview;             // the labelled overview image
  std::filesystem::path screenshot_dir;             // screenshot-NNN.png, one per request
};

// The paper's material for one item: the item's own full manual (what the paper's BM25
// retrieval returns for it; its first max_pages pages, 0 = all) and its parts overview,
// rendered or found in work_dir (rar/assets.hpp), the template sim_next_part.txt and the
// answer's schema sim_next_part_format.json from prompts_dir (empty:
// rar::default_prompts_dir()), screenshots into screenshot_dir. Throws DataError naming the
// item when it has no readable manual page, or the template or schema when it is missing. Each of
// the overview's warnings (placeholder tiles) goes to on_warning.
ClosedLoopMaterial closed_loop_material(
    const Item& item, const std::filesystem::path& work_dir,
    const std::filesystem::path& prompts_dir, int max_pages,
    const std::filesystem::path& screenshot_dir,
    const std::function<void(const std::string&)>& on_warning = {});

// Before each question renders a screenshot (captioned with the step and the question's
// number, so that a question asked again after a chooser error is a new request and not
// the cached answer to the last one), sends the prompt (prompts/sim_next_part.txt with
// {{category}}, {{name}}, {{parts_ct}}, {{last_part}}, {{manual_pages}}, {{placed}},
// {{remaining}}, {{step}}), the manual pages, the overview and the screenshot, in that
// order, through rar::ask_model (methods.hpp: the methods' one path, with the response
// cache, retries, usage and cost) and reads the reply with parse_next_part. The Choice
// carries the question's RequestRecord and AnswerRecord. A failed request is a chooser
// error.
class VlmChooser : public PartChooser {
 public:
  VlmChooser(VlmClient& client, const Item& item, ClosedLoopMaterial material, int width = 1024,
             int height = 1024);
  ~VlmChooser() override;
  Choice next(const SceneState& scene) override;

  struct Stats {
    int requests = 0, failed = 0, cached = 0;
    long prompt_tokens = 0, completion_tokens = 0;
    double cost_usd = 0;
  };
  const Stats& stats() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rar::sim
