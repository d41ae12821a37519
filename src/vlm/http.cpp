// http_post and http_get forward to librar_http.so (http_curl.cpp), loaded on the first
// request, so that a command that never calls a server never maps libcurl.
#include "http.hpp"

#include "vlm/http_plugin.hpp"

namespace rar::vlm_detail {
namespace {

// Throws, naming the command and every path tried, when the plugin cannot be loaded (and
// again on every later call). Kept in a static: it is asked for on every request.
const HttpPluginTable& plugin() {
  static const HttpPluginTable& table = rar::plugin::load<HttpPluginTable>(
      kHttpPluginFile, kHttpPluginEntry, "an HTTP request to the VLM endpoint");
  return table;
}

}  // namespace

HttpResponse http_post(const HttpRequest& request, const std::atomic<bool>& cancel) {
  return plugin().post(request, cancel);
}

HttpResponse http_get(const HttpRequest& request, const std::atomic<bool>& cancel) {
  return plugin().get(request, cancel);
}

}  // namespace rar::vlm_detail
