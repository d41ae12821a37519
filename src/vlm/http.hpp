// One HTTP POST or GET over libcurl, cancellable, with the headers the retry logic needs.
// The transfers run in the plugin librar_http.so (http_curl.cpp), loaded on the first call.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

namespace rar::vlm_detail {

struct HttpResponse {
  bool transport_ok = false;  // false: no complete HTTP response (network error, timeout)
  bool cancelled = false;
  bool tls_rejected = false;  // the server's certificate failed verification: never retried
  bool timed_out = false;     // a timeout (connect, whole request or idle) ended the transfer
  bool connected = false;     // the connection (TCP and TLS) was made and the request sent
  bool idle_timeout = false;  // timed out because nothing arrived for idle_timeout_s
  long status = 0;
  std::string body;
  std::string error;          // curl's description when !transport_ok
  double retry_after_s = -1;  // from a Retry-After header; -1 when absent
  // OpenAI's x-ratelimit-remaining-requests/-tokens and x-ratelimit-reset-requests/-tokens
  // ("6m0s", "20ms", "1s"); -1 when absent.
  long ratelimit_remaining_requests = -1, ratelimit_remaining_tokens = -1;
  double ratelimit_reset_requests_s = -1, ratelimit_reset_tokens_s = -1;
  double seconds = 0;  // request start to last byte
};

struct HttpRequest {
  std::string url;
  std::vector<std::string> headers;  // "Name: value"
  std::string body;                  // POST only
  // When not empty, the POST body instead of `body`: pieces sent one after the other, each
  // text or the base64 of a file's bytes, encoded as the file is read, so that a request in
  // flight does not hold its images (the file is read once per attempt).
  struct Piece {
    std::string text;
    std::string base64_of_file;  // a path; the text is not used when set
  };
  std::vector<Piece> pieces;
  // With idle_timeout false, timeout_s bounds the whole request. With idle_timeout true
  // there is no total limit: the transfer is aborted when no byte is sent or received for
  // timeout_s (a streamed answer that keeps coming is never cut).
  double timeout_s = 300;
  bool idle_timeout = false;
  double connect_timeout_s = 15;
  std::string ca_bundle;  // PEM file of trusted CAs; empty = the system store
  bool verify_tls = true;
};

// Posts `request`. `cancel` is polled during the transfer; when it turns true the transfer
// is aborted and the response is marked cancelled. Thread-safe (one curl handle per thread).
// Throws rar::plugin::LoadError, naming the command, when librar_http.so cannot be loaded.
HttpResponse http_post(const HttpRequest& request, const std::atomic<bool>& cancel);

// The same as a GET of request.url (request.body is not sent).
HttpResponse http_get(const HttpRequest& request, const std::atomic<bool>& cancel);

}  // namespace rar::vlm_detail
