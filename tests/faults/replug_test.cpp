// 100 unplug/replug cycles: the device path is a symlink (as udev's /dev/serial/by-id link),
// removed with the pulled cable (closing the old master) and made again to a fresh pty pair.
// Every cycle must resume collection into the same session, and afterwards the daemon must hold
// the same number of fds (exactly one pty: the current one) and about the same memory.
#include "fault_support.hpp"
#include "linked_tty.hpp"

namespace magcal::faults {
namespace {

constexpr int kCycles = 100;
constexpr int kFramesPerCycle = 10;
constexpr int kWarmUpCycles = 3;  // first allocations of the reconnect path happen here
// Memory allowed to grow over the 100 cycles. What grows by design is the session's samples
// (24 bytes each, 1000 of them here: 24 kB); a leak of one pty fd, buffer or decoder per cycle
// would be 100 of them. Under ASan its allocator's own bookkeeping grows too (measured +13 MB
// over the cycles even without its quarantine); the exit's leak check covers that build.
constexpr std::size_t kRssGrowthLimitKb = kUnderAsan ? 32768 : 2048;
// While the device is away the daemon waits for it (a capped retry timer); 0.2 s
// of CPU in a 2 s window is far above that and far below a retry loop without a pause.
constexpr auto kAwayWindow = std::chrono::seconds(2);
constexpr double kAwayCpuLimitSeconds = 0.2;
// How long one step of a cycle may take to be seen. The daemon sees each in well under a second;
// the bound is for a machine loaded many times over its cores, and costs nothing when it passes.
constexpr auto kStepBound = std::chrono::seconds(15);

TEST(Replug, HundredCyclesResumeTheSessionAndLeakNoFdsOrMemory) {
  LinkedTty tty("magcal-replug");
  auto daemon = daemon_on(tty.path().string(), {"--reconnect-max", "0.2"}, {}, rss_measuring_env());
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  Bridge bridge(11);

  std::uint64_t expected = 0;
  std::uint64_t cycles_done = 0;
  // One cycle: unplug, see it, replug at the same path, see it, stream, see the samples. With
  // `check_away`, also what the daemon does while the device is away: it names the error, keeps
  // answering HTTP and does not spin.
  auto cycle = [&](bool check_away = false) -> ::testing::AssertionResult {
    tty.unplug();
    if (!wait_until([&] { return !connected(*daemon); }, kStepBound))
      return ::testing::AssertionFailure() << "unplug not seen within 15 s";
    if (check_away) {
      const json down = daemon->status();
      if (!down["device"]["error"].is_string())
        return ::testing::AssertionFailure() << "no device error while away: " << down.dump();
      const double cpu_before = daemon->cpu_seconds();
      std::this_thread::sleep_for(kAwayWindow);
      const double cpu_used = daemon->cpu_seconds() - cpu_before;
      if (cpu_used >= kAwayCpuLimitSeconds)
        return ::testing::AssertionFailure()
               << "the daemon spins while the device is away: " << cpu_used << " s CPU in 2 s";
      if (daemon->get("/health").status != 200)
        return ::testing::AssertionFailure() << "/health stopped answering while away";
    }
    tty.plug();
    if (!wait_until([&] { return connected(*daemon); }, kStepBound))
      return ::testing::AssertionFailure() << "replug not seen within 15 s";
    bridge.send(tty.pty(), kFramesPerCycle);
    expected += kFramesPerCycle;
    json status;
    const bool resumed = wait_until(
        [&] {
          status = daemon->status();
          return status.is_object() && status["session"].is_object() &&
                 status["session"]["samples"] == expected;
        },
        kStepBound);
    if (!resumed) return ::testing::AssertionFailure() << "no resume: " << status.dump();
    if (status["session"]["id"] != id || status["session"]["state"] != "collecting")
      return ::testing::AssertionFailure() << "not the same session: " << status.dump();
    ++cycles_done;
    return ::testing::AssertionSuccess();
  };

  bridge.send(tty.pty(), kFramesPerCycle);
  expected += kFramesPerCycle;
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == expected; }, 5s));
  for (int i = 0; i < kWarmUpCycles; ++i) ASSERT_TRUE(cycle(i == 0)) << "warm-up cycle " << i;

  const std::size_t fds_before = settled_fd_count(*daemon);
  const std::size_t rss_before_kb = daemon->vm_rss_kb();
  const auto began = Clock::now();
  for (int i = 0; i < kCycles; ++i)
    ASSERT_TRUE(cycle()) << "cycle " << i << "\n" << daemon->log_text().substr(0, 4000);
  const double seconds = std::chrono::duration<double>(Clock::now() - began).count();
  const std::size_t fds_after = settled_fd_count(*daemon);
  const std::size_t rss_after_kb = daemon->vm_rss_kb();

  const json status = daemon->status();
  std::cout << "[ figures  ] " << kCycles << " replug cycles in " << seconds << " s; fds "
            << fds_before << " -> " << fds_after << "; RSS " << rss_before_kb << " -> "
            << rss_after_kb << " kB; reconnects " << status["device"]["reconnects"] << "\n";
  EXPECT_EQ(fds_after, fds_before)
      << "the daemon's fd count changed over " << kCycles << " replugs";
  const auto ptys = open_ptys(*daemon);
  ASSERT_EQ(ptys.size(), 1u) << "the daemon holds old ptys open";
  EXPECT_EQ(ptys[0], tty.pty().slave_path());
  EXPECT_LT(rss_after_kb, rss_before_kb + kRssGrowthLimitKb);
  EXPECT_EQ(status["device"]["reconnects"], cycles_done);
  // Every frame sent arrived, once: the counters are cumulative over all connections.
  EXPECT_EQ(status["counters"]["frames_ok"], expected);
  EXPECT_EQ(status["counters"]["sequence_gaps"], 0);
  EXPECT_EQ(status["counters"]["bad_crc"], 0);
  const auto kept = parse_samples_csv(daemon->get("/samples").body);
  EXPECT_EQ(kept, bridge.sent());
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
