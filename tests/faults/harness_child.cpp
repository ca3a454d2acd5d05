// The child test process of HarnessChildren.DieWithAKilledTestProcess, which runs it and kills
// it with SIGKILL: starts what the harnesses start (a daemon, a spawn()ed program, one run as
// nobody), writes their pids to the file named by its argument, and waits to be killed. A
// program of its own, not registered with ctest: run alone it has nothing to test.
#include <iostream>

#include "fault_support.hpp"
#include "process_run.hpp"

namespace magcal::faults {
namespace {

fs::path pids_file;

fs::path proc_file(pid_t pid, const char* name) {
  return fs::path("/proc") / std::to_string(pid) / name;
}

TEST(HarnessChild, StartsChildrenAndWaitsToBeKilled) {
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
  const fs::path partial = pids_file.string() + ".partial";
  write_text(partial, std::to_string(daemon.pid()) + " " + std::to_string(tool) + " " +
                          std::to_string(nobody_tool) + "\n");
  fs::rename(partial, pids_file);
  // Until the test kills us; bounded, so a broken parent leaves nothing behind for long.
  wait_until([&] { return ::getppid() != test; }, 120s);
}

}  // namespace
}  // namespace magcal::faults

int main(int argc, char** argv) {
  testing::InitGoogleTest(&argc, argv);
  if (argc != 2) {
    std::cerr << "usage: magcal_harness_child PIDS_FILE (run by the fault tests)\n";
    return 2;
  }
  magcal::faults::pids_file = argv[1];
  return RUN_ALL_TESTS();
}
