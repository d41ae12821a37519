#include "rar/dir_lock.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

#include "rar/log.hpp"

namespace rar {
namespace {

// This process's command line, arguments joined by spaces (from /proc; empty elsewhere).
std::string own_command_line() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::string raw((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  while (!raw.empty() && raw.back() == '\0') raw.pop_back();
  for (char& c : raw)
    if (c == '\0' || c == '\n') c = ' ';
  return raw;
}

// What the holder wrote: "pid\ncommand\n". It writes right after it has the lock, so an
// empty file means it is just starting: look again for a moment before giving up.
std::pair<long, std::string> read_holder(int fd) {
  for (int i = 0; i < 50; ++i) {
    char buf[4096];
    const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
    if (n > 0) {
      std::istringstream in(std::string(buf, static_cast<std::size_t>(n)));
      long pid = 0;
      std::string command;
      in >> pid;
      in.ignore(1);
      std::getline(in, command);
      if (pid > 0) return {pid, command};
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return {0, ""};
}

}  // namespace

DirLock::DirLock(const std::filesystem::path& dir, const std::string& what) {
  std::filesystem::create_directories(dir);
  const std::filesystem::path file = file_in(dir);
  fd_ = ::open(file.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0)
    throw std::runtime_error("cannot open the lock file " + file.string() + ": " +
                             std::strerror(errno));
  while (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    if (errno == EINTR) continue;
    const int error = errno;
    if (error != EWOULDBLOCK) {
      // A file system without flock (some network mounts: ENOLCK): the lock is a guard,
      // not a reason to refuse the work, so say so and go on without it.
      rar::log::warn(
          "cannot lock {}: {}; going on without the lock (two commands writing {} at "
          "once would not be stopped)",
          file.string(), std::strerror(error), dir.string());
      ::close(fd_);
      fd_ = -1;
      return;
    }
    auto [pid, command] = read_holder(fd_);
    ::close(fd_);
    fd_ = -1;
    // A holder that is not rar-eval (flock(1), say) leaves the last rar-eval's note.
    if (pid > 0 && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) {
      command = "the file still names pid " + std::to_string(pid) + ", which has ended";
      pid = 0;
    }
    const std::string who =
        pid > 0 ? "pid " + std::to_string(pid) + (command.empty() ? "" : ": " + command)
                : "a process that has not said which; " +
                      (command.empty() ? std::string("pid unknown") : command);
    throw DirLockBusy(dir.string() + " is in use by another rar-eval (" + who + "), which holds " +
                          file.string() + " until it ends; " + what +
                          " is refused so that nothing is done (or billed) twice. Wait for it "
                          "to finish, or choose another directory",
                      pid, command);
  }
  // Ours: say who has it (the file may hold an earlier holder's text).
  const std::string text = std::to_string(::getpid()) + "\n" + own_command_line() + "\n";
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, text.data(), text.size(), 0) < 0) {
    // Only the note is lost; the lock itself holds.
  }
}

DirLock::~DirLock() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace rar
