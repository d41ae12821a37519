// rar::DirLock: one holder per directory, the holder's pid in DIR/.lock, released when the
// holder goes, and a lock file left behind that locks nothing.
#include "rar/dir_lock.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include "support.hpp"

namespace {

namespace fs = std::filesystem;

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(DirLock, OneHolderItsPidInTheFileReleasedWhenItGoes) {
  rar::test::TempDir tmp;
  const fs::path dir = tmp.path() / "out" / "deeper";  // made when missing
  {
    rar::DirLock held(dir, "test");
    EXPECT_EQ(slurp(dir / ".lock").rfind(std::to_string(::getpid()) + "\n", 0), 0u);
    try {
      rar::DirLock again(dir, "this test's second lock");
      ADD_FAILURE() << "locked twice";
    } catch (const rar::DirLockBusy& e) {
      EXPECT_EQ(e.pid, ::getpid());
      const std::string what = e.what();
      EXPECT_NE(what.find("(pid " + std::to_string(::getpid())), std::string::npos) << what;
      EXPECT_NE(what.find("this test's second lock is refused"), std::string::npos) << what;
    }
  }
  rar::DirLock after(dir, "test");  // released with its holder; the file stays
  EXPECT_TRUE(fs::exists(dir / ".lock"));
}

// A process killed while it holds the lock leaves the file, not the lock.
TEST(DirLock, AKilledHoldersFileLocksNothing) {
  rar::test::TempDir tmp;
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  if (child == 0) {
    rar::DirLock held(tmp.path(), "child");
    (void)!::write(ready[1], "x", 1);
    ::pause();  // until killed
    ::_exit(0);
  }
  char c;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  EXPECT_THROW(rar::DirLock(tmp.path(), "test"), rar::DirLockBusy);
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  EXPECT_EQ(slurp(tmp.path() / ".lock").rfind(std::to_string(child) + "\n", 0), 0u);
  EXPECT_NO_THROW(rar::DirLock(tmp.path(), "test"));
  ::close(ready[0]);
  ::close(ready[1]);
}

}  // namespace
