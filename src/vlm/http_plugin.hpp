// The table of librar_http.so, the plugin that holds libcurl (http_curl.cpp): http.cpp
// forwards http_post and http_get to it, so that libcurl and what it pulls in (a TLS
// stack, Kerberos, LDAP, SSH, HTTP/2) are mapped only by the commands that call a server.
#pragma once

#include <atomic>

#include "rar/plugin.hpp"
#include "vlm/http.hpp"

namespace rar::vlm_detail {

struct HttpPluginTable {
  static constexpr int kAbi = 2;  // bump when this struct or HttpRequest/HttpResponse change
  rar::plugin::PluginHeader header;
  // The transfers themselves, as http.hpp documents http_post and http_get. They never
  // throw; the callbacks libcurl runs during a transfer stay inside the plugin.
  HttpResponse (*post)(const HttpRequest& request, const std::atomic<bool>& cancel);
  HttpResponse (*get)(const HttpRequest& request, const std::atomic<bool>& cancel);
};

inline constexpr const char* kHttpPluginFile = "librar_http.so";
inline constexpr const char* kHttpPluginEntry = "rar_http_plugin";

}  // namespace rar::vlm_detail
