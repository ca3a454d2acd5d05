// A test process that dies without running its destructors (an ASan abort, a crash, kill -9)
// takes the children its harnesses started with it: the daemon, and a program started with
// spawn(), also one run as another user through kAsNobody.
#include <cstdlib>

#include "fault_support.hpp"
#include "process_run.hpp"

namespace magcal::faults {
namespace {

TEST(HarnessChildren, DieWithAKilledTestProcess) {
  const TempDir dir("magcal-harness-children");
  const fs::path pids_file = dir.path() / "pids";
  // The child test process: a program of its own (harness_child.cpp), so that the suite lists
  // no test that only this one may run.
  // Its temp dirs (and its daemon's) go under ours: killed, it removes none of them itself.
  const char* tmpdir = std::getenv("TMPDIR");
  const std::string saved_tmpdir = tmpdir != nullptr ? tmpdir : "";
  ::setenv("TMPDIR", dir.path().c_str(), 1);
  const pid_t child = spawn({MAGCAL_HARNESS_CHILD, pids_file.string()}, dir.path());
  if (tmpdir != nullptr) {
    ::setenv("TMPDIR", saved_tmpdir.c_str(), 1);
  } else {
    ::unsetenv("TMPDIR");
  }
  ASSERT_GT(child, 0);
  const bool named = wait_until([&] { return fs::exists(pids_file); }, 30s);
  if (!named) {
    ::kill(child, SIGKILL);
    ::waitpid(child, nullptr, 0);
  }
  ASSERT_TRUE(named) << read_text(dir.path() / "stdout") << read_text(dir.path() / "stderr");
  std::istringstream pids(read_text(pids_file));
  pid_t daemon = 0, tool = 0, nobody_tool = 0;
  ASSERT_TRUE(pids >> daemon >> tool >> nobody_tool) << read_text(pids_file);
  ASSERT_FALSE(process_gone(daemon));
  ASSERT_FALSE(process_gone(tool));
  ASSERT_FALSE(process_gone(nobody_tool));

  ASSERT_EQ(::kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << status;

  const pid_t children[] = {daemon, tool, nobody_tool};
  const char* names[] = {"magcald", "spawn()ed program", "spawn()ed program as nobody"};
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(wait_until([&] { return process_gone(children[i]); }, 10s))
        << names[i] << " " << children[i] << " outlived the killed test process";
    // Whatever the verdict, nothing of this test keeps running.
    if (!process_gone(children[i])) ::kill(children[i], SIGKILL);
  }
}

}  // namespace
}  // namespace magcal::faults
