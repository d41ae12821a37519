// An advisory lock on a directory that one command at a time may write: a run's --out,
// a merge's --out, a viewer site. Two `rar-eval run --out X` at once would both ask (and
// pay for) every pair; the second is refused at once instead, naming the first.
//
// The lock is flock(2) on DIR/.lock, which holds the pid and command line of the process
// that has it. The kernel drops a flock when its process exits however it ends (SIGKILL,
// a crash), so a .lock left by a killed process locks nothing: whether a directory is in
// use is decided by trying the lock, never by the file being there. The file is never
// removed (removing it while another process waits on it would let two hold "the" lock).
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace rar {

// Thrown when another process holds the lock. what() names the directory, the other
// process's pid and command, and what to do.
class DirLockBusy : public std::runtime_error {
 public:
  DirLockBusy(const std::string& message, long pid, std::string holder)
      : std::runtime_error(message), pid(pid), holder(std::move(holder)) {}
  long pid;            // the holder's pid; 0 when it did not say (yet)
  std::string holder;  // its command line as it wrote it
};

class DirLock {
 public:
  // Creates `dir` and DIR/.lock when missing and takes the lock without waiting; `what`
  // names the command for the message ("this run"). Throws DirLockBusy when another
  // process holds it, std::runtime_error naming the file when it cannot be made. On a file
  // system without flock (ENOLCK) it warns and holds nothing.
  DirLock(const std::filesystem::path& dir, const std::string& what);
  ~DirLock();  // releases it (closing the file)
  DirLock(const DirLock&) = delete;
  DirLock& operator=(const DirLock&) = delete;

  static std::filesystem::path file_in(const std::filesystem::path& dir) { return dir / ".lock"; }

 private:
  int fd_ = -1;
};

}  // namespace rar
