#include "cli/options.hpp"

namespace rar::cli {

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (pos <= s.size()) {
    std::size_t comma = s.find(',', pos);
    std::string tok = s.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    while (!tok.empty() && tok.front() == ' ') tok.erase(0, 1);
    while (!tok.empty() && tok.back() == ' ') tok.pop_back();
    if (!tok.empty()) out.push_back(tok);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return out;
}

void add_endpoint_options(CLI::App& cmd, EndpointOptions& e) {
  auto opt = [&cmd](const std::string& name, auto& value, const std::string& help) {
    return cmd.add_option(name, value, help)->capture_default_str();
  };
  opt("--base-url", e.base_url, "OpenAI-compatible base URL, e.g. https://api.openai.com/v1");
  opt("--model", e.model, "Model name (Azure: also the default deployment)");
  opt("--api-key-env", e.api_key_env,
      "NAME of the environment variable holding the API key (never the key)");
  cmd.add_flag("--azure", e.azure,
               "Azure OpenAI style: deployment URL, api-version, api-key header");
  opt("--azure-deployment", e.azure_deployment, "Azure deployment (default: --model)");
  opt("--azure-api-version", e.azure_api_version, "Azure api-version");
  opt("--temperature", e.temperature, "Sampling temperature");
  opt("--max-tokens", e.max_tokens, "Answer token limit");
  opt("--max-tokens-field", e.max_tokens_field,
      "Request field for --max-tokens: max_tokens, or max_completion_tokens (newer OpenAI "
      "models reject max_tokens)")
      ->check(CLI::IsMember({"max_tokens", "max_completion_tokens"}));
  opt("--top-p", e.top_p, "Nucleus sampling");
  opt("--timeout", e.timeout_s,
      "Seconds per HTTP request; with --stream, the longest silence between chunks");
  cmd.add_flag("--stream", e.stream,
               "Stream answers (server-sent events, usage from the last chunk), so that a long "
               "generation is not cut by --timeout");
  opt("--connect-timeout", e.connect_timeout_s, "Seconds to connect");
  opt("--ca-bundle", e.ca_bundle,
      "PEM file of CA certificates to trust instead of the system store")
      ->type_name("PEM");
  cmd.add_flag("--insecure", e.insecure,
               "Do not verify the server's TLS certificate (self-signed test servers only; "
               "warned about and recorded in the results)");
  opt("--max-retries", e.max_retries, "Retries on 429/5xx/network errors");
  opt("--backoff-initial", e.backoff_initial_s, "First backoff, seconds (doubles)");
  opt("--backoff-max", e.backoff_max_s, "Longest backoff, seconds");
  opt("--concurrency", e.concurrency, "Requests in flight (and items worked on) at once");
  opt("--rpm", e.rpm, "Requests per minute limit (0: none)");
  opt("--tpm", e.tpm, "Tokens per minute limit (0: none)");
  opt("--image-format", e.images.format, "jpeg or png")->check(CLI::IsMember({"jpeg", "png"}));
  opt("--image-max-side", e.images.max_side, "Longest image side sent, pixels");
  opt("--image-quality", e.images.quality, "JPEG quality 1-100");
  opt("--detail", e.images.detail, "Image detail: low, high or auto")
      ->check(CLI::IsMember({"low", "high", "auto"}));
}

}  // namespace rar::cli
