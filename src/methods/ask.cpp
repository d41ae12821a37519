// The one path by which a request reaches the model and its answer becomes a record: the
// methods' solver (src/runner/solvers.cpp) and the closed loop's chooser
// (src/sim/closed_loop.cpp) both ask through ask_model.
#include <filesystem>

#include "rar/methods.hpp"

namespace rar {

std::vector<PromptMessage> prompt_record(const ChatRequest& request) {
  std::vector<PromptMessage> out;
  for (const Message& m : request.messages) {
    PromptMessage msg{m.role, {}};
    for (const ContentPart& p : m.content)
      msg.parts.push_back(p.is_image() ? PromptPart{"", std::filesystem::absolute(p.image)}
                                       : PromptPart{p.text, {}});
    out.push_back(std::move(msg));
  }
  return out;
}

RequestParams params_record(const EndpointOptions& o) {
  RequestParams p;
  p.temperature = o.temperature;
  p.max_tokens = o.max_tokens;
  p.top_p = o.top_p;
  p.seed = o.seed;
  p.json_schema = o.json_schema;
  p.stream = o.stream;
  p.reasoning_effort = o.reasoning_effort;
  return p;
}

Asked ask_model(VlmClient& client, const ChatRequest& request) {
  Asked asked;
  const ChatResult& r = asked.result = client.complete(request);
  const EndpointOptions& o = client.options();
  AnswerRecord& a = asked.answer;
  a.model = o.model;
  a.served_model = client.redact(r.served_model);
  a.system_fingerprint = client.redact(r.system_fingerprint);
  a.request_hash = r.request_hash;
  a.params = params_record(o);
  if (a.params->seed) *a.params->seed += request.sample;  // as sent
  a.usage = {r.usage.prompt_tokens, r.usage.cached_prompt_tokens, r.usage.completion_tokens,
             r.usage.reasoning_tokens};
  if (r.cost_known) a.cost_usd = r.cost_usd;
  a.latency_s = r.latency_s;
  a.elapsed_s = r.elapsed_s;
  a.cached = r.cached;
  a.batch = r.batch;
  a.batch_id = r.batch_id;
  a.attempts = r.attempts;
  a.finish_reason = client.redact(r.finish_reason);
  if (r.ok)
    a.raw_text = client.redact(r.text);
  else
    a.http_status = r.http_status;
  return asked;
}

}  // namespace rar
