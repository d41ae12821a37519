// The cost estimate before the first request (`run`, docs/VLM.md "Cost estimate and cap"):
// every pair the run will ask, its request built as it will be sent, its tokens estimated
// by the client (VlmClient::estimate) and priced by the client's one price table.
#include <fmt/format.h>

#include <mutex>
#include <nlohmann/json.hpp>

#include "rar/log.hpp"
#include "rar/methods.hpp"
#include "rar/run_settings.hpp"
#include "rar/runner.hpp"
#include "rar/util.hpp"

namespace rar {

long expected_answer_tokens(const Item& item) {
  // The answer the prompt asks for, {"connections": [[a, b], ...]}, holding the item's
  // true connections: 4 characters a token, as for the prompt's text.
  nlohmann::json doc{{"connections", nlohmann::json::array()}};
  for (const auto& [a, b] : item.connections) doc["connections"].push_back({a, b});
  return static_cast<long>(doc.dump(-1).size() + 3) / 4;
}

RunEstimate estimate_run(VlmClient& client, MaterialSource& materials, const PromptSet& prompts,
                         const std::vector<RunConfig>& configs,
                         const std::vector<const Item*>& items, const ResultsFile& existing,
                         unsigned workers, int samples) {
  RunEstimate out;
  const RequestBuilder builder(prompts, materials);
  // Each pair with the number of its samples still to ask (--samples: the samples of one
  // pair differ only in their seed, so one request is built and counted that many times).
  struct Pair {
    const RunConfig* config;
    const Item* item;
    int asks;
  };
  std::vector<Pair> pairs;
  for (const RunConfig& c : configs) {
    if (!c.needs_endpoint()) continue;
    for (const Item* item : items) {
      int asks = 0;
      for (int sample = 0; sample < std::max(1, samples); ++sample) {
        const ResultLine* done = existing.find(c.id(), item->id(), sample);
        if (!done || !done->is_final()) ++asks;
      }
      if (asks > 0) pairs.push_back({&c, item, asks});
    }
  }
  // Built as the run builds them (pages rendered, examples retrieved, images encoded: work
  // the run then finds done), on as many threads as the run asks at once.
  std::mutex mu;
  parallel_for(pairs.size(), workers, [&](std::size_t i) {
    const auto& [c, item, asks] = pairs[i];
    try {
      RequestEstimate e = client.estimate(builder.build(c->method, *item).request);
      e.completion_tokens = expected_answer_tokens(*item);
      std::lock_guard lock(mu);
      for (int k = 0; k < asks; ++k) out.tokens += e;
    } catch (const std::exception& e) {  // the run reports it on the pair's line
      std::lock_guard lock(mu);
      ++out.unbuilt;
      rar::log::debug("estimate: {} {}: {}", c->id(), item->id(), e.what());
    }
  });
  Usage u;
  u.prompt_tokens = out.tokens.prompt_tokens();
  u.completion_tokens = out.tokens.completion_tokens;
  out.list_usd = client.cost(u, false);
  out.batch_usd = client.cost(u, true);
  Usage most = u;
  most.completion_tokens = out.tokens.requests * static_cast<long>(client.options().max_tokens);
  out.list_max_usd = client.cost(most, false);
  return out;
}

std::string RunEstimate::text() const {
  std::string s = fmt::format(
      "estimate: {} requests, {} prompt tokens ({} text, {} in {} images) and ~{} answer tokens",
      tokens.requests, tokens.prompt_tokens(), tokens.text_tokens, tokens.image_tokens,
      tokens.images, tokens.completion_tokens);
  if (unbuilt > 0)
    s += fmt::format(" ({} requests could not be built and are not counted)", unbuilt);
  if (list_usd)
    s += fmt::format(
        "; cost ${:.4f} at list price, ${:.4f} at batch price (at most ${:.4f} if "
        "every answer used --max-tokens)",
        *list_usd, batch_usd.value_or(*list_usd), list_max_usd.value_or(*list_usd));
  else
    s += "; no cost: the price table has no price for the model";
  return s;
}

}  // namespace rar
