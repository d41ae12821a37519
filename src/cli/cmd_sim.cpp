// rar-eval sim: replays assembly plans on the simulated Jetbot (Bullet) and tabulates the
// episodes like the paper's Table 7.
#include <fmt/format.h>

#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "rar/dataset.hpp"
#include "rar/log.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar::cli {
namespace {

// The paper's five robot items, with the two the dataset lacks replaced (docs/SIM.md).
constexpr const char* kPaperItems =
    "Bench/applaro,Chair/applaro_3,Table/lack,Desk/flisat,Shelf/laiva";

struct SimOptions {
  std::string item;
  std::string items;
  std::filesystem::path plan;
  std::filesystem::path results;
  std::string run_config;  // which config of a run's results.jsonl
  std::filesystem::path out;
  unsigned seed = 1;
  double max_speed = 0.4;
  double max_turn = 3.0;
  double time_limit = 60.0;
  bool continue_after_invalid = false;
  std::filesystem::path frames;
  bool contact_sheet = false;
  // closed loop
  bool closed_loop = false;
  EndpointOptions endpoint;
  std::filesystem::path cache;
  std::filesystem::path prompts;
  int max_pages = 0;
};

// The paper's Reason-Act loop for one item, a screenshot per question.
sim::Episode run_closed_loop(const GlobalOptions& g, const SimOptions& o, const Item& item,
                             const sim::EpisodeConfig& cfg, const std::filesystem::path& out,
                             sim::FrameSink* frames) {
  const sim::ClosedLoopMaterial m = sim::closed_loop_material(
      item, g.work, o.prompts, o.max_pages, out / (sim::episode_stem(item.id()) + ".screenshots"),
      [](const std::string& w) { rar::log::warn("{}", w); });
  CacheOptions cache;
  cache.path = o.cache;
  std::unique_ptr<VlmClient> client;
  try {
    client = std::make_unique<VlmClient>(o.endpoint, cache, g.work / "vlm");
  } catch (const std::invalid_argument& e) {  // a flag to change: a usage error
    throw CLI::ValidationError(e.what());
  }
  sim::VlmChooser chooser(*client, item, m);
  sim::Episode ep = sim::run_episode(item, chooser, item.connections,
                                     "closed_loop:" + o.endpoint.model, cfg, frames);
  const auto& st = chooser.stats();
  rar::log::info(
      "sim {}: closed loop: {} requests ({} failed, {} from the cache), {} + {} tokens, "
      "${:.4f}",
      item.id(), st.requests, st.failed, st.cached, st.prompt_tokens, st.completion_tokens,
      st.cost_usd);
  return ep;
}

sim::Plan plan_for(const SimOptions& o, const Item& item) {
  if (!o.plan.empty()) return sim::read_plan_file(o.plan, item);
  if (!o.results.empty()) return sim::plan_from_results(o.results, item, o.run_config);
  return sim::ground_truth_plan(item);
}

nlohmann::ordered_json summary_json(const std::vector<sim::Episode>& eps) {
  nlohmann::ordered_json j;
  j["version"] = 1;
  auto& rows = j["episodes"] = nlohmann::ordered_json::array();
  for (const auto& e : eps)
    rows.push_back({{"item", e.item},
                    {"parts", e.parts},
                    {"actions", e.action_count()},
                    {"outcome", e.outcome},
                    {"valid_placed", e.valid_placed},
                    {"first_invalid_step", e.first_invalid_step},
                    {"plan_source", e.plan_source},
                    {"path_length_m", e.path_length},
                    {"sim_time_s", e.sim_time},
                    {"wall_time_s", e.wall_time},
                    {"cpu_time_s", e.cpu_time},
                    {"real_time_factor", e.real_time_factor()},
                    {"cpu_real_time_factor", e.cpu_real_time_factor()}});
  return j;
}

// The flag combinations sim refuses, as usage errors naming the flags.
void check_sim_flags(const SimOptions& o) {
  if (o.item.empty() == o.items.empty())
    throw CLI::ValidationError("--item/--items", "give exactly one of --item or --items");
  if (!o.plan.empty() && !o.results.empty())
    throw CLI::ValidationError("--plan/--results", "give at most one of --plan or --results");
  if (!o.plan.empty() && !o.items.empty())
    throw CLI::ValidationError("--plan", "a plan file is for one --item");
  if (o.closed_loop && (!o.plan.empty() || !o.results.empty()))
    throw CLI::ValidationError("--closed-loop", "the closed loop takes no --plan or --results");
  if (o.closed_loop && (o.endpoint.base_url.empty() || o.endpoint.model.empty()))
    throw CLI::ValidationError("--closed-loop", "needs --base-url and --model");
  if (o.max_speed <= 0 || o.max_turn <= 0 || o.time_limit <= 0)
    throw CLI::ValidationError("--max-speed/--max-turn/--time-limit", "must be positive");
}

sim::EpisodeConfig episode_config(const SimOptions& o) {
  sim::EpisodeConfig cfg;
  cfg.world.seed = o.seed;
  cfg.world.max_speed = o.max_speed;
  cfg.world.max_turn_rate = o.max_turn;
  cfg.control.time_limit = o.time_limit;
  cfg.stop_at_invalid = !o.continue_after_invalid;
  return cfg;
}

void run_sim(const GlobalOptions& g, const SimOptions& o) {
  check_sim_flags(o);
  Dataset ds = Dataset::load(data_dir(g));
  const std::string ids = o.items == "paper" ? kPaperItems : (o.item.empty() ? o.items : o.item);
  const auto items = ds.select(ids);
  const std::filesystem::path out = o.out.empty() ? g.work / "sim" : o.out;
  const sim::EpisodeConfig cfg = episode_config(o);

  std::vector<sim::Episode> episodes;
  for (const Item* item : items) {
    std::unique_ptr<sim::FrameRecorder> recorder;
    const std::string stem = sim::episode_stem(item->id());
    if (!o.frames.empty() || o.contact_sheet)
      recorder = std::make_unique<sim::FrameRecorder>(
          o.frames.empty() ? std::filesystem::path{}
                           : (items.size() > 1 ? o.frames / stem : o.frames));
    sim::Episode ep;
    if (o.closed_loop) {
      ep = run_closed_loop(g, o, *item, cfg, out, recorder.get());
    } else {
      const sim::Plan plan = plan_for(o, *item);
      rar::log::info("sim {}: {} parts, plan {} ({})", item->id(), item->parts_ct,
                     fmt::join(plan.order, " "), plan.source);
      ep = sim::run_plan(*item, plan, cfg, recorder.get());
    }
    if (recorder) {
      const auto sheet = out / (stem + ".contact.png");
      recorder->write_contact_sheet(sheet);
      rar::log::info("sim {}: {} frames written, contact sheet {}", item->id(),
                     recorder->frames_written(), sheet.string());
    }
    const auto log = out / (stem + ".episode.json");
    write_file_atomic(log, sim::episode_log_json(ep));
    rar::log::info(
        "sim {}: {} ({} of {} validly placed), {} actions, {:.1f} s simulated in {:.2f} s "
        "({:.0f}x real time; CPU {:.2f} s, {:.0f}x); log {}",
        item->id(), ep.outcome, ep.valid_placed, ep.parts, ep.action_count(), ep.sim_time,
        ep.wall_time, ep.real_time_factor(), ep.cpu_time, ep.cpu_real_time_factor(), log.string());
    if (!ep.stop_reason.empty()) rar::log::info("sim {}: stopped: {}", item->id(), ep.stop_reason);
    episodes.push_back(std::move(ep));
  }
  const std::string table = sim::episode_table_markdown(episodes);
  write_file_atomic(out / "table.md", table);
  write_file_atomic(out / "summary.json", summary_json(episodes).dump(2) + "\n");
  std::cout << table;
}

}  // namespace

void add_sim_command(CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<SimOptions>();
  auto* cmd = app.add_subcommand(
      "sim",
      "Replay an assembly plan on a simulated Jetbot (Bullet, headless, deterministic): the robot "
      "fetches each part's cube in plan order and places it in the assembly area. A step is valid "
      "when the part has a ground-truth connection to a part already placed. Without --plan or "
      "--results the plan is the ground-truth order (breadth first over connection_relation). "
      "Writes <out>/<Category>_<name>.episode.json, table.md and summary.json; prints the table.");
  cmd->add_option("--item", o->item, "One item, Category/name")->type_name("ID");
  cmd->add_option("--items", o->items,
                  "Comma-separated items, or 'paper' for the paper's Table 7 items (Desk/flisat "
                  "and Shelf/laiva stand in for Desk_micke and Shelf_kallax)")
      ->type_name("LIST");
  cmd->add_option("--plan", o->plan,
                  "Plan file: part ids in order (whitespace/comma separated) or JSON {\"order\": "
                  "[...], \"connections\": [[i, j], ...]}")
      ->check(CLI::ExistingFile);
  cmd->add_option("--results", o->results,
                  "Predictions JSONL, or a run's results.jsonl (or its dir): the item's "
                  "predicted connections give the plan")
      ->check(CLI::ExistingPath);
  cmd->add_option("--run-config", o->run_config,
                  "With --results from rar-eval run: the run config whose predictions drive the "
                  "robot (default: the only one, else full-manual)")
      ->type_name("ID");
  cmd->add_option("--out", o->out, "Output dir (default <work>/sim)")->type_name("DIR");
  cmd->add_option("--seed", o->seed, "Storage layout seed")->capture_default_str();
  cmd->add_option("--max-speed", o->max_speed, "Robot speed limit, m/s")->capture_default_str();
  cmd->add_option("--max-turn", o->max_turn, "Robot turn-rate limit, rad/s")->capture_default_str();
  cmd->add_option("--time-limit", o->time_limit, "Simulated seconds allowed per action")
      ->capture_default_str();
  cmd->add_option(
         "--frames", o->frames,
         "Write a PNG after every action (frame-NNNNN.png; per item in DIR/<Category>_<name> "
         "with --items) and a contact sheet <out>/<Category>_<name>.contact.png")
      ->type_name("DIR");
  cmd->add_flag("--contact-sheet", o->contact_sheet,
                "Render only the key frames and write the contact sheet");
  cmd->add_flag("--closed-loop", o->closed_loop,
                "The paper's Reason-Act loop: before each step the VLM gets a screenshot, the "
                "item's manual pages and parts overview and names the next part "
                "(prompts/sim_next_part.txt)");
  // The endpoint flags of `run`; the loop asks one question at a time (concurrency 1).
  o->endpoint.concurrency = 1;
  add_endpoint_options(*cmd, o->endpoint);
  cmd->add_option("--cache", o->cache, "SQLite response cache for --closed-loop")
      ->type_name("FILE");
  cmd->add_option("--prompts", o->prompts,
                  "Prompt templates dir (default $RAR_PROMPTS_DIR, else prompts/ beside the "
                  "binary or in ../share/rar-eval/, else the source tree's)")
      ->type_name("DIR");
  cmd->add_option("--max-pages", o->max_pages, "Send at most N manual pages (0 = all)")
      ->capture_default_str();
  cmd->add_flag("--continue-after-invalid", o->continue_after_invalid,
                "Keep placing after an invalid step (the outcome still counts the valid prefix)");
  cmd->callback([&g, o] { run_sim(g, *o); });
}

}  // namespace rar::cli
