// The curl side of http.hpp, built into librar_http.so (the only file that includes
// libcurl). http.cpp forwards http_post and http_get here through HttpPluginTable.
#include <curl/curl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "vlm/http_plugin.hpp"

namespace rar::vlm_detail {
namespace {

using Clock = std::chrono::steady_clock;

void global_init() {
  static std::once_flag once;
  std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
}

struct EasyCleanup {
  void operator()(CURL* curl) const { curl_easy_cleanup(curl); }
};
struct SlistFree {
  void operator()(curl_slist* list) const { curl_slist_free_all(list); }
};
using EasyPtr = std::unique_ptr<CURL, EasyCleanup>;
using SlistPtr = std::unique_ptr<curl_slist, SlistFree>;

// A curl handle per thread, so that connections are kept alive between a worker's calls.
CURL* thread_handle() {
  thread_local EasyPtr handle = [] {
    global_init();
    return EasyPtr(curl_easy_init());
  }();
  return handle.get();
}

// What the callbacks of one transfer share.
struct Transfer {
  CURL* curl = nullptr;
  HttpResponse* response = nullptr;
  const std::atomic<bool>* cancel = nullptr;
  double idle_s = 0;  // > 0: abort when nothing moves for this long once connected
  Clock::time_point last_activity = Clock::now();
  curl_off_t dl = 0, ul = 0;
  bool idle_expired = false;
};

size_t on_body(char* data, size_t size, size_t n, void* user) {
  auto* t = static_cast<Transfer*>(user);
  t->response->body.append(data, size * n);
  t->last_activity = Clock::now();
  return size * n;
}

// Retry-After is either delay-seconds or an HTTP-date.
double parse_retry_after(std::string value) {
  while (!value.empty() && (value.back() == '\r' || value.back() == '\n' || value.back() == ' '))
    value.pop_back();
  while (!value.empty() && value.front() == ' ') value.erase(0, 1);
  if (value.empty()) return -1;
  char* end = nullptr;
  double s = std::strtod(value.c_str(), &end);
  if (end && *end == '\0') return s >= 0 ? s : -1;
  time_t when = curl_getdate(value.c_str(), nullptr);
  if (when < 0) return -1;
  double delta = std::difftime(when, std::time(nullptr));
  return delta > 0 ? delta : 0;
}

// OpenAI's reset durations: "1s", "6m0s", "20ms", "1h2m3.5s"; a plain number is seconds.
// -1 when unreadable.
double parse_duration(const std::string& v) {
  double total = 0;
  bool any = false;
  const char* p = v.c_str();
  while (*p == ' ') ++p;
  while (*p && *p != '\r' && *p != '\n' && *p != ' ') {
    char* end = nullptr;
    const double x = std::strtod(p, &end);
    if (end == p) return -1;
    p = end;
    any = true;
    if (p[0] == 'm' && p[1] == 's') {
      total += x / 1000;
      p += 2;
    } else if (*p == 'h') {
      total += x * 3600, ++p;
    } else if (*p == 'm') {
      total += x * 60, ++p;
    } else if (*p == 's') {
      total += x, ++p;
    } else if (*p == '\0' || *p == '\r' || *p == '\n' || *p == ' ') {
      total += x;
    } else {
      return -1;
    }
  }
  return any ? total : -1;
}

// The value of header `line` when its name is `name` (lower case, with the colon).
bool header_value(const std::string& line, const std::string& name, std::string* value) {
  if (line.size() <= name.size()) return false;
  for (size_t i = 0; i < name.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(line[i])) != name[i]) return false;
  *value = line.substr(name.size());
  return true;
}

size_t on_header(char* data, size_t size, size_t n, void* user) {
  auto* t = static_cast<Transfer*>(user);
  t->last_activity = Clock::now();
  std::string line(data, size * n);
  std::string v;
  HttpResponse& r = *t->response;
  if (header_value(line, "x-ratelimit-remaining-requests:", &v))
    r.ratelimit_remaining_requests = std::strtol(v.c_str(), nullptr, 10);
  else if (header_value(line, "x-ratelimit-remaining-tokens:", &v))
    r.ratelimit_remaining_tokens = std::strtol(v.c_str(), nullptr, 10);
  else if (header_value(line, "x-ratelimit-reset-requests:", &v))
    r.ratelimit_reset_requests_s = parse_duration(v);
  else if (header_value(line, "x-ratelimit-reset-tokens:", &v))
    r.ratelimit_reset_tokens_s = parse_duration(v);
  static const std::string kName = "retry-after:";
  if (line.size() > kName.size()) {
    bool match = true;
    for (size_t i = 0; i < kName.size() && match; ++i)
      match = std::tolower(static_cast<unsigned char>(line[i])) == kName[i];
    if (match) t->response->retry_after_s = parse_retry_after(line.substr(kName.size()));
  }
  return size * n;
}

// A body sent in pieces (HttpRequest::pieces): text as it is, files as the base64 of their
// bytes, encoded a block at a time as libcurl asks for more.
struct PieceReader {
  const std::vector<HttpRequest::Piece>* pieces = nullptr;
  std::size_t index = 0, offset = 0;  // into pieces[index]'s text, or its encoded buffer
  std::FILE* file = nullptr;
  std::string buffer;  // the base64 of the last block read from `file`
  bool file_done = false;
  ~PieceReader() { close(); }
  void close() {
    if (file) std::fclose(file);
    file = nullptr;
  }
  void rewind() {
    close();
    index = offset = 0;
    buffer.clear();
    file_done = false;
  }
};

void base64_block(const unsigned char* in, std::size_t n, std::string& out) {
  static const char* kTable = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  for (std::size_t i = 0; i < n; i += 3) {
    const unsigned v = in[i] << 16 | (i + 1 < n ? in[i + 1] << 8 : 0) | (i + 2 < n ? in[i + 2] : 0);
    out += kTable[v >> 18 & 63];
    out += kTable[v >> 12 & 63];
    out += i + 1 < n ? kTable[v >> 6 & 63] : '=';
    out += i + 2 < n ? kTable[v & 63] : '=';
  }
}

std::uint64_t pieces_size(const std::vector<HttpRequest::Piece>& pieces, std::string* error) {
  std::uint64_t total = 0;
  for (const HttpRequest::Piece& p : pieces) {
    if (p.base64_of_file.empty()) {
      total += p.text.size();
      continue;
    }
    std::FILE* f = std::fopen(p.base64_of_file.c_str(), "rb");
    if (!f || std::fseek(f, 0, SEEK_END) != 0) {
      if (f) std::fclose(f);
      *error = "cannot read " + p.base64_of_file;
      return 0;
    }
    const long n = std::ftell(f);
    std::fclose(f);
    total += 4 * ((static_cast<std::uint64_t>(n) + 2) / 3);
  }
  return total;
}

size_t on_read(char* out, size_t size, size_t n, void* user) {
  auto* r = static_cast<PieceReader*>(user);
  const size_t want = size * n;
  size_t written = 0;
  while (written < want && r->index < r->pieces->size()) {
    const HttpRequest::Piece& p = (*r->pieces)[r->index];
    if (p.base64_of_file.empty()) {
      const size_t k = std::min(want - written, p.text.size() - r->offset);
      std::memcpy(out + written, p.text.data() + r->offset, k);
      written += k;
      r->offset += k;
      if (r->offset == p.text.size()) ++r->index, r->offset = 0;
      continue;
    }
    if (r->offset < r->buffer.size()) {
      const size_t k = std::min(want - written, r->buffer.size() - r->offset);
      std::memcpy(out + written, r->buffer.data() + r->offset, k);
      written += k;
      r->offset += k;
      continue;
    }
    r->buffer.clear();
    r->offset = 0;
    if (r->file_done) {  // its last block is sent: the next piece
      r->file_done = false;
      ++r->index;
      continue;
    }
    if (!r->file) r->file = std::fopen(p.base64_of_file.c_str(), "rb");
    if (!r->file) return CURL_READFUNC_ABORT;
    unsigned char block[48 * 1024];  // a multiple of 3: padding only after the last block
    const size_t got = std::fread(block, 1, sizeof block, r->file);
    if (got < sizeof block) {
      r->close();
      r->file_done = true;
    }
    base64_block(block, got, r->buffer);
  }
  return written;
}

int on_seek(void* user, curl_off_t offset, int origin) {
  if (offset != 0 || origin != SEEK_SET) return CURL_SEEKFUNC_CANTSEEK;
  static_cast<PieceReader*>(user)->rewind();
  return CURL_SEEKFUNC_OK;
}

// Polled by libcurl while the transfer runs (at least about once a second, and whenever
// data moves): cancellation and the idle timeout.
int on_progress(void* user, curl_off_t, curl_off_t dlnow, curl_off_t, curl_off_t ulnow) {
  auto* t = static_cast<Transfer*>(user);
  if (t->cancel->load()) return 1;
  if (t->idle_s <= 0) return 0;
  auto now = Clock::now();
  curl_off_t pretransfer = 0;
  curl_easy_getinfo(t->curl, CURLINFO_PRETRANSFER_TIME_T, &pretransfer);
  // Connecting is bounded by the connect timeout; the idle clock starts once connected.
  if (pretransfer <= 0 || dlnow != t->dl || ulnow != t->ul) {
    t->dl = dlnow;
    t->ul = ulnow;
    t->last_activity = now;
    return 0;
  }
  if (std::chrono::duration<double>(now - t->last_activity).count() > t->idle_s) {
    t->idle_expired = true;
    return 1;
  }
  return 0;
}

HttpResponse perform(const HttpRequest& request, const std::atomic<bool>& cancel, bool post) {
  HttpResponse response;
  CURL* curl = thread_handle();
  if (!curl) {
    response.error = "curl_easy_init failed";
    return response;
  }
  curl_easy_reset(curl);
  SlistPtr headers;
  for (const std::string& h : request.headers) {
    curl_slist* list = curl_slist_append(headers.get(), h.c_str());
    if (!list) {  // out of memory; the list so far is still owned by `headers`
      response.error = "curl_slist_append failed";
      return response;
    }
    headers.release();
    headers.reset(list);
  }
  Transfer transfer;
  transfer.curl = curl;
  transfer.response = &response;
  transfer.cancel = &cancel;
  char errbuf[CURL_ERROR_SIZE] = {0};
  curl_easy_setopt(curl, CURLOPT_URL, request.url.c_str());
  curl_easy_setopt(curl, CURLOPT_HTTPHEADER, headers.get());
  PieceReader reader;
  reader.pieces = &request.pieces;
  if (post && !request.pieces.empty()) {
    std::string error;
    const std::uint64_t size = pieces_size(request.pieces, &error);
    if (!error.empty()) {
      response.error = error;
      return response;
    }
    curl_easy_setopt(curl, CURLOPT_POST, 1L);
    curl_easy_setopt(curl, CURLOPT_READFUNCTION, on_read);
    curl_easy_setopt(curl, CURLOPT_READDATA, &reader);
    curl_easy_setopt(curl, CURLOPT_SEEKFUNCTION, on_seek);
    curl_easy_setopt(curl, CURLOPT_SEEKDATA, &reader);
    curl_easy_setopt(curl, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(size));
  } else if (post) {
    curl_easy_setopt(curl, CURLOPT_POST, 1L);
    curl_easy_setopt(curl, CURLOPT_POSTFIELDS, request.body.data());
    curl_easy_setopt(curl, CURLOPT_POSTFIELDSIZE_LARGE,
                     static_cast<curl_off_t>(request.body.size()));
  } else {
    curl_easy_setopt(curl, CURLOPT_HTTPGET, 1L);
  }
  if (request.idle_timeout) {
    // No total limit. libcurl's low-speed check (under 1 byte/s for timeout_s, in whole
    // seconds) is the backstop; the progress callback enforces timeout_s itself, exactly.
    transfer.idle_s = request.timeout_s;
    curl_easy_setopt(curl, CURLOPT_TIMEOUT_MS, 0L);
    curl_easy_setopt(curl, CURLOPT_LOW_SPEED_LIMIT, 1L);
    curl_easy_setopt(curl, CURLOPT_LOW_SPEED_TIME,
                     std::max(1L, static_cast<long>(std::ceil(request.timeout_s))));
  } else {
    curl_easy_setopt(curl, CURLOPT_TIMEOUT_MS, static_cast<long>(request.timeout_s * 1000));
  }
  curl_easy_setopt(curl, CURLOPT_CONNECTTIMEOUT_MS,
                   static_cast<long>(request.connect_timeout_s * 1000));
  curl_easy_setopt(curl, CURLOPT_NOSIGNAL, 1L);
  // Set explicitly rather than trusting libcurl's defaults (curl_easy_reset restores them,
  // but a build or an environment could change them).
  curl_easy_setopt(curl, CURLOPT_SSL_VERIFYPEER, request.verify_tls ? 1L : 0L);
  curl_easy_setopt(curl, CURLOPT_SSL_VERIFYHOST, request.verify_tls ? 2L : 0L);
  if (!request.ca_bundle.empty()) curl_easy_setopt(curl, CURLOPT_CAINFO, request.ca_bundle.c_str());
  curl_easy_setopt(curl, CURLOPT_ACCEPT_ENCODING, "");
  curl_easy_setopt(curl, CURLOPT_WRITEFUNCTION, on_body);
  curl_easy_setopt(curl, CURLOPT_WRITEDATA, &transfer);
  curl_easy_setopt(curl, CURLOPT_HEADERFUNCTION, on_header);
  curl_easy_setopt(curl, CURLOPT_HEADERDATA, &transfer);
  curl_easy_setopt(curl, CURLOPT_NOPROGRESS, 0L);
  curl_easy_setopt(curl, CURLOPT_XFERINFOFUNCTION, on_progress);
  curl_easy_setopt(curl, CURLOPT_XFERINFODATA, &transfer);
  curl_easy_setopt(curl, CURLOPT_ERRORBUFFER, errbuf);

  auto start = Clock::now();
  CURLcode rc = curl_easy_perform(curl);
  response.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  curl_off_t pretransfer = 0;
  curl_easy_getinfo(curl, CURLINFO_PRETRANSFER_TIME_T, &pretransfer);
  response.connected = pretransfer > 0;
  // The options point into this frame (headers, error buffer, callbacks' data).
  curl_easy_setopt(curl, CURLOPT_HTTPHEADER, nullptr);
  curl_easy_setopt(curl, CURLOPT_ERRORBUFFER, nullptr);
  if (rc == CURLE_OK) {
    response.transport_ok = true;
    curl_easy_getinfo(curl, CURLINFO_RESPONSE_CODE, &response.status);
    return response;
  }
  if (rc == CURLE_ABORTED_BY_CALLBACK && transfer.idle_expired) {
    response.timed_out = response.idle_timeout = true;
    char text[64];
    std::snprintf(text, sizeof text, "no data for %g s", request.timeout_s);
    response.error = text;
    return response;
  }
  response.cancelled = rc == CURLE_ABORTED_BY_CALLBACK;
  response.timed_out = rc == CURLE_OPERATION_TIMEDOUT;
  response.idle_timeout = response.timed_out && request.idle_timeout && response.connected;
  response.tls_rejected = rc == CURLE_PEER_FAILED_VERIFICATION || rc == CURLE_SSL_CACERT_BADFILE;
  response.error = std::string(curl_easy_strerror(rc));
  if (errbuf[0]) response.error += std::string(": ") + errbuf;
  return response;
}

HttpResponse curl_post(const HttpRequest& request, const std::atomic<bool>& cancel) {
  return perform(request, cancel, true);
}

HttpResponse curl_get(const HttpRequest& request, const std::atomic<bool>& cancel) {
  return perform(request, cancel, false);
}

const HttpPluginTable kTable{{HttpPluginTable::kAbi, sizeof(HttpPluginTable)}, curl_post, curl_get};

}  // namespace
}  // namespace rar::vlm_detail

extern "C" __attribute__((visibility("default"))) const rar::plugin::PluginHeader*
rar_http_plugin() {
  return &rar::vlm_detail::kTable.header;
}
