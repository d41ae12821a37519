// The item page: one (config, item) line, with the overview, the retrieved images, the
// prompt as sent, the raw answer, the graph, the facts and its sim episode.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <set>
#include <system_error>

#include "rar/log.hpp"
#include "rar/sim.hpp"
#include "rar/util.hpp"
#include "view/site_context.hpp"

namespace rar::view::detail {

namespace {

// The episode as the item page shows it, read by the sim stage's reader; null when the log
// cannot be read (the page says so).
json sim_model(const SiteContext& c, const fs::path& page_dir, const fs::path& episode,
               const std::string& item) {
  sim::EpisodeLogSummary ep;
  try {
    ep = sim::read_episode_log(episode);
  } catch (const std::exception& e) {
    rar::log::warn("{}", e.what());
    return nullptr;
  }
  json steps = json::array();
  for (const auto& s : ep.steps) {
    json fixed = s.fixed_to;
    steps.push_back({{"step", std::to_string(s.step)},
                     {"part", std::to_string(s.part)},
                     {"valid", s.valid ? "true" : "false"},
                     {"executed", s.executed ? "true" : "false"},
                     {"fixed_to", fixed.dump()},
                     {"chooser", s.chooser}});
  }
  // The closed loop's questions, each with its typed answer (rar::AnswerRecord), in order.
  json questions = json::array();
  long prompt_tokens = 0, completion_tokens = 0;
  double cost = 0;
  int cached = 0, priced = 0;
  for (std::size_t i = 0; i < ep.questions.size(); ++i) {
    const sim::Question& q = ep.questions[i];
    const AnswerRecord& a = *q.answer;
    prompt_tokens += a.usage.prompt_tokens;
    completion_tokens += a.usage.completion_tokens;
    cost += a.cost_usd.value_or(0);
    priced += a.cost_usd ? 1 : 0;
    cached += a.cached ? 1 : 0;
    const std::string choice = q.outcome == "done"   ? std::string("done")
                               : q.part >= 0         ? fmt::format("part {}", q.part)
                               : q.outcome == "part" ? std::string("?")
                                                     : std::string("none");
    questions.push_back(
        {{"n", std::to_string(i + 1)},
         {"step", std::to_string(q.step)},
         {"outcome", q.outcome},
         {"choice", choice},
         {"valid", q.outcome == "part" ? (q.valid ? "yes" : "no") : "-"},
         {"has_error", !q.error.empty()},
         {"error", q.error},
         {"parse", a.parse_strategy.empty() ? std::string("-") : a.parse_strategy},
         {"tokens", fmt::format("{} / {}", a.usage.prompt_tokens, a.usage.completion_tokens)},
         {"latency", fmt::format("{:.2f} s", a.latency_s)},
         {"cost", a.cost_usd ? fmt::format("${:.4f}", *a.cost_usd) : std::string("unknown")},
         {"cached", a.cached ? "yes" : "no"},
         {"raw", a.raw_text ? *a.raw_text
                            : fmt::format("(no answer: HTTP {})", a.http_status.value_or(0))}});
  }
  const std::string questions_note =
      ep.questions.empty()
          ? ""
          : fmt::format(
                "{} questions to {}: {} prompt + {} completion tokens, cost {}, {} answered "
                "from the response cache. Step is the 0-based step asked for; latency is "
                "the model's (0 for a cache hit).",
                ep.questions.size(), ep.questions.front().answer->model, prompt_tokens,
                completion_tokens,
                priced == 0 ? std::string("unknown (no price for the model)")
                            : fmt::format("${:.4f}{}", cost,
                                          priced < static_cast<int>(ep.questions.size())
                                              ? " (of the answers with a price)"
                                              : ""),
                cached);
  const fs::path contact = episode.parent_path() / (sim::episode_stem(item) + ".contact.png");
  json contact_model = image_model(c, page_dir, fs::absolute(contact).lexically_normal());
  return {{"file", link(page_dir, fs::absolute(episode).lexically_normal())},
          {"outcome", ep.outcome},
          {"valid_placed", std::to_string(ep.valid_placed)},
          {"parts", std::to_string(ep.parts)},
          {"stop_reason", ep.stop_reason},
          {"contact", contact_model.is_null() ? json(false) : contact_model},
          {"steps", steps},
          {"questions", questions},
          {"questions_any", !questions.empty()},
          {"questions_note", questions_note}};
}

}  // namespace
// The item page of one (config, item) line.
std::string item_page(const SiteContext& c, const RunInput& run, const ResultLine& line,
                      const Item& item, const fs::path& page_dir) {
  const std::optional<AnswerRecord>& answer = line.answer;
  const std::optional<RequestRecord>& request = line.request;
  const bool has_hits = request && request->has_retrieval_hits;
  // What every command scores the line as (rar::scored_prediction): cleaned, dropped counted.
  const Prediction scored = scored_prediction(line, item);
  const EdgeSet& predicted = scored.edges;
  const ItemScore score = score_item(item, predicted);

  json m;
  m["title"] = line.item + " · " + line.config;
  m["crumbs"] = json::array({crumb("../../../index.html", "runs"), crumb("../index.html", run.id)});
  m["item"] = line.item;
  m["config"] = line.config;
  m["category"] = item.category;
  m["parts"] = item.parts_ct;
  m["status"] = to_string(line.status);
  m["reason"] = line.reason;
  m["has_reason"] = !line.reason.empty();

  // The overview the model saw: the prompt's first image, else the work index's.
  const std::vector<fs::path> images = prompt_images(line);
  fs::path overview;
  bool in_prompt = false;
  std::size_t first_retrieved = 0;
  if (!images.empty()) {
    overview = resolve_image(c, images.front());
    in_prompt = true;
    first_retrieved = 1;
  } else if (auto e = c.index.find(line.item); e != c.index.end()) {
    overview = e->second.overview;
  }
  const bool overview_foreign = in_prompt && c.foreign.count(overview) > 0;
  json ov = overview.empty() || overview_foreign ? json() : image_model(c, page_dir, overview);
  json missing = json::array(), foreign = json::array();
  m["overview_foreign"] = overview_foreign ? json(images.front().string()) : json(false);
  if (overview_foreign) {
    m["overview"] = false;
    m["overview_missing"] = "";
    foreign.push_back(images.front().string());
  } else if (!ov.is_null()) {
    ov["in_prompt"] = in_prompt;
    m["overview"] = ov;
    m["overview_missing"] = "";
  } else {
    m["overview"] = false;
    m["overview_missing"] =
        overview.empty()
            ? "No overview: the line records no prompt and the work dir's index.json has none "
              "for this item (rar-eval prepare writes it)."
            : "The overview " + overview.filename().string() + " could not be read.";
    if (!overview.empty()) missing.push_back(overview.filename().string());
  }

  json retrieved = json::array();
  for (std::size_t i = first_retrieved; i < images.size(); ++i) {
    const fs::path p = resolve_image(c, images[i]);
    if (c.foreign.count(p)) {
      foreign.push_back(images[i].string());
      continue;
    }
    json im = image_model(c, page_dir, p);
    if (im.is_null()) {
      missing.push_back(p.filename().string());
      continue;
    }
    im["caption"] = fmt::format("image {}: {}", i + 1, image_caption(c, p));
    // Its retrieval score: the hit of the item the image came from.
    std::string score = "score not recorded";
    if (has_hits) {
      const std::string from = image_item(c, p);
      const std::vector<RecordedHit>& hits = request->retrieval_hits;
      auto hit = std::find_if(hits.begin(), hits.end(),
                              [&](const RecordedHit& h) { return h.item == from; });
      score = hit != hits.end() ? hit_label(*hit)
              : from.empty()    ? "source item unknown; no score"
                                : "no score for " + from;
    }
    im["score"] = score;
    retrieved.push_back(std::move(im));
  }
  json retrieved_items = json::array();
  if (has_hits)
    for (const RecordedHit& h : request->retrieval_hits)
      retrieved_items.push_back(h.item + " (" + hit_label(h) + ")");
  else if (request)
    for (const std::string& r : request->retrieved) retrieved_items.push_back(r);
  m["retrieved"] = retrieved;
  m["retrieved_items"] = retrieved_items;
  m["retrieved_items_any"] = !retrieved_items.empty();
  m["missing_images"] = missing;
  m["missing_images_any"] = !missing.empty();
  m["foreign_images"] = foreign;
  m["foreign_images_any"] = !foreign.empty();
  m["retrieved_note"] =
      line.offline ? "An offline predictor: nothing was retrieved or sent."
      : images.empty()
          ? "This line records no prompt (written before the runner recorded one, or the request "
            "was never built)."
          : fmt::format(
                "{} retrieved image(s) after the overview, with the item and page each came "
                "from and its retriever's score (BM25: higher is closer; CLIP or thumbnail "
                "FAISS: squared L2 distance between unit vectors, lower is closer).{}",
                images.size() - first_retrieved,
                has_hits ? ""
                         : " This line was written before the runner recorded "
                           "retrieval scores: score not recorded.");

  // The prompt, text as sent and each image where it was.
  json messages = json::array();
  int n_image = 0;
  if (request)
    for (const PromptMessage& msg : request->prompt) {
      json parts = json::array();
      for (const PromptPart& part : msg.parts) {
        if (part.is_image()) {
          ++n_image;
          parts.push_back({{"is_text", false},
                           {"is_image", true},
                           {"text", ""},
                           {"n", n_image},
                           {"label", image_caption(c, part.image)}});
        } else {
          parts.push_back({{"is_text", true},
                           {"is_image", false},
                           {"text", part.text},
                           {"n", 0},
                           {"label", ""}});
        }
      }
      messages.push_back({{"role", msg.role.empty() ? "?" : msg.role}, {"parts", parts}});
    }
  m["messages"] = messages;
  m["prompt_note"] = messages.empty() ? "No prompt recorded for this line."
                                      : "Messages in order; [image N: ...] marks where each "
                                        "image was sent.";

  m["raw_answer"] =
      answer && answer->raw_text
          ? *answer->raw_text
          : std::string(line.offline ? "(offline predictor: no answer)" : "(no answer recorded)");
  m["parse"] = answer && !answer->parse_strategy.empty() ? answer->parse_strategy
               : line.offline                            ? "offline"
                                                         : "-";
  // What validation dropped: from the model's answer when it was parsed, and what the
  // scoring rule dropped from the recorded entries (a line edited by hand).
  const DroppedEntries d = answer && answer->dropped ? *answer->dropped : DroppedEntries{};
  const int out_of_range = d.out_of_range + scored.out_of_range;
  const int self_loops = d.self_loops + scored.self_loops;
  const int duplicates = d.duplicates + scored.duplicates;
  if ((answer && answer->dropped) || out_of_range + self_loops + duplicates > 0)
    m["dropped"] = fmt::format(
        "Dropped by validation: {} out of range, {} self-loops, {} duplicates, {} malformed "
        "entries.",
        out_of_range, self_loops, duplicates, d.malformed);
  else
    m["dropped"] = "";

  json facts = json::array();
  auto fact = [&](const std::string& label, const std::string& value) {
    facts.push_back({{"label", label}, {"value", value}});
  };
  m["is_tree"] = line.is_tree();
  if (line.is_tree()) {
    // The predicted and true trees side by side, and the tree metrics.
    json tree = tree_section(c, item, line);
    for (const json& f : tree["facts"]) facts.push_back(f);
    m["tree"] = std::move(tree);
    m["graph"] = "";
  } else {
    m["tree"] = false;
    // The graph, on one layout of the parts.
    m["graph"] = c.templates.render("graph", graph_model(item, predicted));
    for (const Metric& metric : all_metrics())
      fact(metric_label(metric), format_metric(metric.spec(), metric_value(score, metric)));
    fact("TP / FP / FN", fmt::format("{} / {} / {}", score.tp, score.fp, score.fn));
    fact("Predicted / true connections",
         fmt::format("{} / {}", predicted.size(), item.connections.size()));
  }
  if (answer) {
    const AnswerRecord& a = *answer;
    fact("Tokens (prompt / cached / completion)",
         fmt::format("{} / {} / {}", a.usage.prompt_tokens, a.usage.cached_prompt_tokens,
                     a.usage.completion_tokens));
    fact("Latency", fmt::format("{:.2f} s", a.latency_s));
    fact("Elapsed (with retries)", fmt::format("{:.2f} s", a.elapsed_s));
    fact("Attempts", std::to_string(a.attempts));
    fact("Cost", a.cost_usd ? fmt::format("${:.4f}", *a.cost_usd)
                            : std::string("unknown (no price for the model)"));
    fact("Cache hit", a.cached ? "yes" : "no");
    if (!a.served_model.empty()) fact("Served model", a.served_model);
    if (!a.finish_reason.empty()) fact("Finish reason", a.finish_reason);
    if (!a.request_hash.empty()) fact("Request hash", a.request_hash);
  }
  m["facts"] = facts;

  // run --samples N: the item's N answers side by side, each scored by the one rule.
  json samples = json::array();
  if (const int n = run.results.samples(line.config); n > 1)
    for (int s = 0; s < n; ++s) {
      const ResultLine* l = run.results.find(line.config, line.item, s);
      if (!l) {
        samples.push_back({{"n", std::to_string(s)},
                           {"status", "missing"},
                           {"f1", "-"},
                           {"edges", "-"},
                           {"seed", "-"},
                           {"raw", "(no line for this sample)"}});
        continue;
      }
      const Prediction p = scored_prediction(*l, item);
      const ItemScore sc = score_item(item, p.edges);
      const std::optional<AnswerRecord>& a = l->answer;
      samples.push_back(
          {{"n", std::to_string(s)},
           {"status", to_string(l->status)},
           {"f1", fmt3(sc.f1)},
           {"edges", std::to_string(p.edges.size())},
           {"seed", a && a->params && a->params->seed ? std::to_string(*a->params->seed) : "-"},
           {"raw", a && a->raw_text ? *a->raw_text : std::string("(no answer recorded)")}});
    }
  m["samples"] = samples;
  m["samples_any"] = !samples.empty();
  m["samples_count"] = std::to_string(samples.size());

  const fs::path episode =
      find_episode(fs::is_directory(run.dir) ? run.dir : run.dir.parent_path(), line.item);
  json sim = episode.empty() ? json() : sim_model(c, page_dir, episode, line.item);
  m["sim"] = sim.is_null() ? json(false) : sim;
  m["sim_note"] = episode.empty() ? "No sim episode for this item in the results dir (rar-eval sim "
                                    "--out into it, or its sim/, writes one)."
                                  : "The episode file could not be read.";
  return c.templates.render("item", m);
}

}  // namespace rar::view::detail
