// The paper's Reason-Act loop: before each step a screenshot, the retrieved manual and the
// parts overview go to the VLM, which names the next part.
#include <fmt/format.h>

#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "rar/assets.hpp"
#include "rar/methods.hpp"
#include "rar/parse.hpp"
#include "rar/sim.hpp"
#include "rar/template.hpp"
#include "rar/util.hpp"
#include "rar/vlm.hpp"

namespace rar::sim {

namespace {

std::string id_list(const std::vector<int>& ids) {
  if (ids.empty()) return "none";
  std::string s;
  for (int i : ids) s += (s.empty() ? "" : ", ") + std::to_string(i);
  return s;
}

}  // namespace

ClosedLoopMaterial closed_loop_material(const Item& item, const std::filesystem::path& work_dir,
                                        const std::filesystem::path& prompts_dir, int max_pages,
                                        const std::filesystem::path& screenshot_dir,
                                        const std::function<void(const std::string&)>& on_warning) {
  const ManualPages pages = render_manual_pages(item, work_dir);
  if (pages.pages.empty())
    throw DataError("sim --closed-loop: item " + item.id() + ": no readable manual pages" +
                    (pages.errors.empty() ? std::string() : ": " + pages.errors.front()));
  const PartsOverview overview = render_parts_overview(item, work_dir);
  if (on_warning)
    for (const auto& w : overview.warnings) on_warning(w);
  ClosedLoopMaterial m;
  const std::filesystem::path dir = prompts_dir.empty() ? default_prompts_dir() : prompts_dir;
  m.prompt_file = dir / "sim_next_part.txt";
  if (!std::filesystem::exists(m.prompt_file))
    throw DataError("sim --closed-loop: prompt template " + m.prompt_file.string() + " not found");
  m.response_format_file = dir / "sim_next_part_format.json";
  if (!std::filesystem::exists(m.response_format_file))
    throw DataError("sim --closed-loop: the answer's schema " + m.response_format_file.string() +
                    " not found");
  for (const auto& p : pages.pages) {
    if (max_pages > 0 && static_cast<int>(m.manual_pages.size()) >= max_pages) break;
    m.manual_pages.push_back(p.image);
  }
  m.parts_overview = overview.image;
  m.screenshot_dir = screenshot_dir;
  return m;
}

Choice parse_next_part(const std::string& text) {
  Choice c;
  c.raw = text;
  const ObjectAnswer found = parse_object_answer(text, {"next_part", "done"});
  c.parse_strategy = to_string(found.strategy);
  if (!found.ok()) {
    c.error = found.error;
    return c;
  }
  const auto j = nlohmann::json::parse(found.object);  // parse_object_answer wrote it
  if (j.contains("done") && j["done"] == true) {
    c.done = true;
    return c;
  }
  if (!j.contains("next_part")) {
    c.error = found.strategy == ParseStrategy::kPartial
                  ? "the reply was cut before its \"next_part\""
                  : "reply has no \"next_part\"";
    return c;
  }
  const auto& v = j["next_part"];
  if (v.is_number_integer()) {
    c.part = v.get<int>();
  } else if (v.is_string()) {
    // "3" or "part_3"
    std::string s = v.get<std::string>();
    if (s.rfind("part_", 0) == 0) s = s.substr(5);
    std::size_t used = 0;
    try {
      c.part = std::stoi(s, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != s.size()) c.error = "\"next_part\" is not a part number: " + v.dump();
  } else {
    c.error = "\"next_part\" is not a part number: " + v.dump();
  }
  return c;
}

struct VlmChooser::Impl {
  VlmClient& client;
  const Item& item;
  ClosedLoopMaterial material;
  std::string prompt_template;
  nlohmann::json response_format;  // null: none
  SceneRenderer renderer;
  Stats stats;

  Impl(VlmClient& c, const Item& i, ClosedLoopMaterial m, int w, int h)
      : client(c), item(i), material(std::move(m)), renderer(w, h) {
    prompt_template = read_file(material.prompt_file);
    if (!material.response_format_file.empty()) {
      response_format =
          nlohmann::json::parse(read_file(material.response_format_file), nullptr, false);
      if (response_format.is_discarded() || !response_format.is_object())
        throw DataError(material.response_format_file.string() + ": not a JSON object");
    }
  }
};

VlmChooser::VlmChooser(VlmClient& client, const Item& item, ClosedLoopMaterial material, int width,
                       int height)
    : impl_(std::make_unique<Impl>(client, item, std::move(material), width, height)) {}
VlmChooser::~VlmChooser() = default;

const VlmChooser::Stats& VlmChooser::stats() const { return impl_->stats; }

Choice VlmChooser::next(const SceneState& scene) {
  auto& m = *impl_;
  std::vector<int> remaining;
  for (int i = 0; i < m.item.parts_ct; ++i)
    if (!scene.world->is_placed(i)) remaining.push_back(i);
  const std::string prompt =
      render_template(m.material.prompt_file.string(), m.prompt_template,
                      {{"category", m.item.category},
                       {"name", m.item.name},
                       {"parts_ct", std::to_string(m.item.parts_ct)},
                       {"last_part", std::to_string(m.item.parts_ct - 1)},
                       {"manual_pages", std::to_string(m.material.manual_pages.size())},
                       {"placed", id_list(scene.placed)},
                       {"remaining", id_list(remaining)},
                       {"step", std::to_string(scene.step + 1)}});
  // A fresh screenshot per question, named and captioned by the question's number (first,
  // so that a narrow screenshot still shows it): a question asked again after a chooser
  // error is then a new request, not the cached answer to the one before.
  const int question = m.stats.requests;
  const auto shot = m.material.screenshot_dir / fmt::format("screenshot-{:03d}.png", question);
  write_file_atomic(shot, m.renderer.render_png(
                              *scene.world, fmt::format("question {}, step {}: {}", question + 1,
                                                        scene.step + 1, m.item.id())));

  ChatRequest req;
  Message user;
  user.role = "user";
  user.content.push_back({prompt, {}});
  for (const auto& page : m.material.manual_pages) user.content.push_back({"", page});
  if (!m.material.parts_overview.empty()) user.content.push_back({"", m.material.parts_overview});
  user.content.push_back({"", shot});
  req.messages.push_back(std::move(user));
  // The same constraint every method's request carries (sent unless --no-json-schema):
  // without it a small model answers prose where its schema-bound answer is valid JSON.
  if (!m.response_format.is_null()) req.response_format = m.response_format;

  RequestRecord sent;
  sent.images = req.image_count();
  sent.retrieved = {m.item.id()};  // the item's own manual and overview
  sent.prompt = prompt_record(req);
  for (PromptMessage& msg : sent.prompt)
    for (PromptPart& part : msg.parts) part.text = m.client.redact(part.text);

  ++m.stats.requests;
  // The methods' one path: cache, retries, limits, usage, cost, redaction.
  Asked asked = ask_model(m.client, req);
  const ChatResult& r = asked.result;
  AnswerRecord& answer = asked.answer;
  m.stats.prompt_tokens += answer.usage.prompt_tokens;
  m.stats.completion_tokens += answer.usage.completion_tokens;
  m.stats.cost_usd += answer.cost_usd.value_or(0);
  m.stats.cached += answer.cached ? 1 : 0;
  Choice c;
  if (!r.ok) {
    ++m.stats.failed;
    c.raw = r.text;
    c.error = "vlm request failed: " + r.error;
  } else {
    c = parse_next_part(answer.raw_text.value_or(""));
    answer.parse_strategy = c.parse_strategy;
    if (r.truncated()) answer.partial = c.parse_strategy == to_string(ParseStrategy::kPartial);
    if (!c.error.empty() && r.truncated())
      c.error = fmt::format(
          "the answer was cut at --max-tokens {} (finish_reason length) before it "
          "held a choice: {}",
          m.client.options().max_tokens, c.error);
  }
  c.request = std::make_shared<const RequestRecord>(std::move(sent));
  c.answer = std::make_shared<const AnswerRecord>(std::move(answer));
  return c;
}

}  // namespace rar::sim
