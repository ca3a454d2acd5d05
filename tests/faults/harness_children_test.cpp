// A test process that dies without running its destructors (an ASan abort, a crash, kill -9)
// takes the children its harnesses started with it: the daemon, and a program started with
// spawn(), also one run as another user through kAsNobody.
#include <cstdlib>

#include "fault_support.hpp"
#include "process_run.hpp"

namespace magcal::faults {
namespace {

constexpr const char* kPidsFileVariable = "MAGCAL_HARNESS_PIDS_FILE";

fs::path proc_file(pid_t pid, const char* name) {
  return fs::path("/proc") / std::to_string(pid) / name;
}

// Not a test of its own: the child test process of the test below, which runs this binary with
// a filter that picks it. Starts what the harnesses start, writes their pids, waits to be killed.
TEST(HarnessChildren, DISABLED_ChildStartsChildrenAndWaitsToBeKilled) {
  const char* pids_file = std::getenv(kPidsFileVariable);
  ASSERT_NE(pids_file, nullptr) << "run by HarnessChildren.DieWithAKilledTestProcess only";
  const pid_t test = ::getppid();
  DaemonProcess daemon(DaemonConfig{});
  start_healthy(daemon);
  const TempDir scratch("magcal-harness-child"), nobody_scratch("magcal-harness-child");
  std::vector<std::string> as_nobody = kAsNobody;
  as_nobody.insert(as_nobody.end(), {"/bin/sleep", "600"});
  const pid_t tool = spawn({"/bin/sleep", "600"}, scratch.path());
  const pid_t nobody_tool = spawn(as_nobody, nobody_scratch.path());
  // Both run sleep by now, so the one through setpriv has changed its uid (which clears the
  // parent-death signal unless setpriv keeps it).
  for (const pid_t pid : {tool, nobody_tool}) {
    ASSERT_TRUE(wait_until([&] { return read_text(proc_file(pid, "comm")) == "sleep\n"; }, 30s))
        << pid << ": " << read_text(proc_file(pid, "cmdline"));
  }
  // Written whole, then renamed, so the parent never reads half a line.
  const fs::path partial = std::string(pids_file) + ".partial";
  write_text(partial, std::to_string(daemon.pid()) + " " + std::to_string(tool) + " " +
                          std::to_string(nobody_tool) + "\n");
  fs::rename(partial, pids_file);
  // Until the test kills us; bounded, so a broken parent leaves nothing behind for long.
  wait_until([&] { return ::getppid() != test; }, 120s);
}

TEST(HarnessChildren, DieWithAKilledTestProcess) {
  const TempDir dir("magcal-harness-children");
  const fs::path pids_file = dir.path() / "pids";
  ::setenv(kPidsFileVariable, pids_file.c_str(), 1);
  const pid_t child =
      spawn({fs::read_symlink("/proc/self/exe").string(), "--gtest_also_run_disabled_tests",
             "--gtest_filter=HarnessChildren.DISABLED_ChildStartsChildrenAndWaitsToBeKilled"},
            dir.path());
  ::unsetenv(kPidsFileVariable);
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
