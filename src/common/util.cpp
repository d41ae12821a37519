#include "rar/util.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "common/crypto_plugin.hpp"

namespace rar {
namespace {

std::string hex(const unsigned char* d, unsigned n) {
  static const char* digits = "0123456789abcdef";
  std::string s(2 * n, '0');
  for (unsigned i = 0; i < n; ++i) {
    s[2 * i] = digits[d[i] >> 4];
    s[2 * i + 1] = digits[d[i] & 15];
  }
  return s;
}

std::runtime_error io_error(const std::string& what, const std::filesystem::path& p) {
  return std::runtime_error(what + " " + p.string() + ": " + std::strerror(errno));
}

const CryptoPlugin& crypto() {
  return plugin::load<CryptoPlugin>(kCryptoPluginFile, kCryptoPluginEntry,
                                    "hashing (SHA-256) or base64 encoding");
}

}  // namespace

std::string sha256_hex(std::string_view bytes) {
  unsigned char md[32];
  if (!crypto().sha256(bytes.data(), bytes.size(), md)) throw std::runtime_error("SHA-256 failed");
  return hex(md, sizeof md);
}

std::string base64_encode(std::string_view bytes) {
  std::string out(4 * ((bytes.size() + 2) / 3), '\0');
  out.resize(crypto().base64(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(),
                             out.data()));
  return out;
}

std::string sha256_file(const std::filesystem::path& path) { return sha256_hex(read_file(path)); }

std::string printable(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  auto escape = [&out](unsigned char c) {
    static const char* digits = "0123456789abcdef";
    out += "\\x";
    out += digits[c >> 4];
    out += digits[c & 15];
  };
  auto cont = [&](std::size_t i) {
    return i < text.size() && (static_cast<unsigned char>(text[i]) & 0xc0) == 0x80;
  };
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c < 0x80) {
      if (c < 0x20 || c == 0x7f)
        escape(c);
      else
        out += static_cast<char>(c);
      ++i;
      continue;
    }
    // The length of a well-formed sequence starting here (no overlongs, no surrogates,
    // nothing above U+10FFFF), or 0.
    std::size_t n = 0;
    const auto c1 = i + 1 < text.size() ? static_cast<unsigned char>(text[i + 1]) : 0;
    if (c >= 0xc2 && c <= 0xdf && cont(i + 1))
      n = c == 0xc2 && c1 < 0xa0 ? 0 : 2;  // U+0080..U+009F are C1 controls: escaped
    else if (c >= 0xe0 && c <= 0xef && cont(i + 1) && cont(i + 2) && !(c == 0xe0 && c1 < 0xa0) &&
             !(c == 0xed && c1 >= 0xa0))
      n = 3;
    else if (c >= 0xf0 && c <= 0xf4 && cont(i + 1) && cont(i + 2) && cont(i + 3) &&
             !(c == 0xf0 && c1 < 0x90) && !(c == 0xf4 && c1 >= 0x90))
      n = 4;
    if (n == 0) {
      escape(c);
      ++i;
    } else {
      out.append(text.substr(i, n));
      i += n;
    }
  }
  return out;
}

std::string read_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw io_error("cannot open", path);
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw io_error("cannot read", path);
  return ss.str();
}

void write_file_atomic(const std::filesystem::path& path, std::string_view bytes) {
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  auto tmp = path;
  tmp += ".tmp." + std::to_string(::getpid()) + "." +
         std::to_string(std::hash<std::thread::id>{}(std::this_thread::get_id()));
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw io_error("cannot create", tmp);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    if (!out) throw io_error("cannot write", tmp);
  }
  std::filesystem::rename(tmp, path);
}

namespace {

// Writes all of `bytes` and fsyncs; returns an error text, empty on success.
std::string write_all_and_sync(int fd, std::string_view bytes) {
  const char* p = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    ssize_t w = ::write(fd, p, left);
    if (w < 0) {
      if (errno == EINTR) continue;
      // EFBIG: main() ignores SIGXFSZ, so a file size limit fails the write like a full
      // disk (ENOSPC) instead of killing the process without a word.
      if (errno == EFBIG)
        return std::string(std::strerror(errno)) + " (the file size limit, ulimit -f)";
      return std::strerror(errno);
    }
    p += w;
    left -= static_cast<std::size_t>(w);
  }
  if (::fsync(fd) != 0) return std::string("fsync: ") + std::strerror(errno);
  return {};
}

int open_for_append(const std::filesystem::path& path) {
  int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw io_error("cannot open for append", path);
  return fd;
}

}  // namespace

DurableLog::DurableLog(const std::filesystem::path& path)
    : path_(path), fd_(open_for_append(path)) {
  // A crash mid-append leaves a last line without its newline; end it, so that the first
  // line appended now is not glued onto the torn one (readers skip the torn line alone).
  const off_t size = ::lseek(fd_, 0, SEEK_END);
  char last = '\n';
  if (size > 0 && ::pread(fd_, &last, 1, size - 1) == 1 && last != '\n') {
    std::string error = write_all_and_sync(fd_, "\n");
    if (!error.empty()) {
      ::close(fd_);
      throw std::runtime_error("cannot append to " + path.string() + ": " + error);
    }
  }
}

DurableLog::~DurableLog() { ::close(fd_); }

void DurableLog::append(std::string_view line) {
  std::unique_lock lock(mu_);
  pending_.append(line);
  pending_.push_back('\n');
  const std::uint64_t mine = ++queued_;
  while (durable_ < mine && error_.empty()) {
    if (flushing_) {
      flushed_.wait(lock);
      continue;
    }
    // This thread leads the next flush: everything queued so far goes in one write.
    flushing_ = true;
    std::string batch;
    batch.swap(pending_);
    const std::uint64_t upto = queued_;
    lock.unlock();
    std::string error = write_all_and_sync(fd_, batch);
    lock.lock();
    flushing_ = false;
    if (error.empty())
      durable_ = upto;
    else
      error_ = error;
    flushed_.notify_all();
  }
  if (!error_.empty())
    throw std::runtime_error("cannot append to " + path_.string() + ": " + error_);
}

std::filesystem::path default_prompts_dir() {
  if (const char* env = std::getenv("RAR_PROMPTS_DIR"); env && *env) return env;
  std::vector<std::filesystem::path> candidates;
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path() / "prompts");
    candidates.push_back(exe.parent_path().parent_path() / "share" / "rar-eval" / "prompts");
  }
  candidates.emplace_back(RAR_SOURCE_PROMPTS_DIR);
  for (const auto& dir : candidates)
    if (std::filesystem::is_directory(dir, ec)) return dir;
  return candidates.back();
}

void parallel_for(std::size_t n, unsigned workers, const std::function<void(std::size_t)>& body) {
  if (workers == 0) workers = std::max(1u, std::thread::hardware_concurrency());
  workers = static_cast<unsigned>(std::min<std::size_t>(workers, n));
  if (workers <= 1) {
    for (std::size_t i = 0; i < n; ++i) body(i);
    return;
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr first;
  std::mutex m;
  std::vector<std::thread> pool;
  for (unsigned w = 0; w < workers; ++w) {
    pool.emplace_back([&] {
      for (std::size_t i; (i = next.fetch_add(1)) < n;) {
        try {
          body(i);
        } catch (...) {
          std::lock_guard<std::mutex> lock(m);
          if (!first) first = std::current_exception();
          next = n;  // stop handing out work
        }
      }
    });
  }
  for (auto& t : pool) t.join();
  if (first) std::rethrow_exception(first);
}

}  // namespace rar
