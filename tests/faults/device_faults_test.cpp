// Devices that misbehave without going away: one that falls silent (stale, still connected),
// one that floods random bytes at the pty's full speed (counters climb, memory bounded,
// /status keeps answering, and real frames after the flood are decoded again).
#include <algorithm>
#include <cstring>
#include <random>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

TEST(SilentDevice, IsStaleButConnectedAndRecoversWhenFramesReturn) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--stale-after", "0.5"});
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(21);
  // The last frame reaches the daemon after this moment, so it cannot be stale before +0.5 s.
  const auto silent_since = Clock::now();
  bridge.send(pty, 50);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 50; }, 5s));
  ASSERT_EQ(daemon->status()["device"]["stale"], false);

  json status;
  ASSERT_TRUE(wait_until(
      [&] {
        status = daemon->status();
        return status["device"]["stale"] == true;
      },
      3s))
      << status.dump();
  const double seconds_to_stale =
      std::chrono::duration<double>(Clock::now() - silent_since).count();
  std::cout << "[ figures  ] stale after " << seconds_to_stale
            << " s of silence (--stale-after 0.5)\n";
  EXPECT_GE(seconds_to_stale, 0.5);
  EXPECT_EQ(status["device"]["connected"], true);
  EXPECT_EQ(status["device"]["error"], nullptr);
  EXPECT_GE(status["device"]["last_frame_age_s"].get<double>(), 0.5);
  EXPECT_EQ(status["state"], "collecting");
  EXPECT_EQ(status["session"]["samples"], 50);

  // The log says so (the housekeeping tick, every 0.5 s, logs the transitions).
  EXPECT_TRUE(
      wait_until([&] { return daemon->log_text().find("is stale") != std::string::npos; }, 2s))
      << daemon->log_text();

  // The device sends again, at 50 Hz, until the log has seen it (the tick must land in a
  // non-stale moment; a burst shorter than --stale-after could fall between two ticks).
  Streamer streamer(bridge, pty.master_fd(), 50);
  ASSERT_TRUE(wait_until(
      [&] {
        status = daemon->status();
        return status["device"]["stale"] == false;
      },
      2s))
      << status.dump();
  EXPECT_TRUE(
      wait_until([&] { return daemon->log_text().find("sends again") != std::string::npos; }, 3s))
      << daemon->log_text();
  streamer.stop();
  EXPECT_TRUE(wait_until([&] { return session_samples(*daemon) == 50 + streamer.written(); }, 2s))
      << daemon->status().dump();
  EXPECT_EQ(daemon->status()["counters"]["sequence_gaps"], 0);

  // Silent again: stale again, and /metrics says so as well as /status.
  EXPECT_TRUE(wait_until([&] { return daemon->status()["device"]["stale"] == true; }, 3s));
  EXPECT_NE(daemon->get("/metrics").body.find("magcal_device_stale 1"), std::string::npos);
}

TEST(FloodingDevice, CountersClimbMemoryStaysBoundedAndStatusAnswers) {
  // RSS the flood may add: the decoder keeps at most a frame's worth of bytes; what a leak per
  // read (4 KiB buffers, ~10^4 reads a second) would add is hundreds of MB in 5 s. Under ASan
  // its allocator's bookkeeping adds ~6 MB; the exit's leak check covers that build.
  constexpr std::size_t kRssGrowthLimitKb = kUnderAsan ? 16384 : 4096;
  constexpr auto kFloodTime = 5s;
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, {}, rss_measuring_env());
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(31);
  bridge.send(pty, 100);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 100; }, 5s));
  const std::size_t rss_before_kb = daemon->vm_rss_kb();
  const json before = daemon->status()["counters"];

  std::atomic<bool> flooding{true};
  std::atomic<std::uint64_t> garbage_bytes{0};
  std::thread flood([&] {
    std::mt19937_64 random(42);
    std::vector<std::uint8_t> chunk(4096);
    while (flooding) {
      for (std::size_t i = 0; i < chunk.size(); i += 8) {
        const std::uint64_t bits = random();
        std::memcpy(chunk.data() + i, &bits, 8);
      }
      if (!write_while(pty.master_fd(), chunk, flooding)) break;
      garbage_bytes += chunk.size();
    }
  });

  // Meanwhile: /status latency and the daemon's RSS, every 100 ms.
  std::vector<double> latencies_ms;
  std::size_t rss_max_kb = rss_before_kb;
  int unanswered = 0;
  const auto flood_end = Clock::now() + kFloodTime;
  while (Clock::now() < flood_end) {
    const auto asked = Clock::now();
    const json status = daemon->status();
    latencies_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - asked).count());
    if (!status.is_object()) ++unanswered;
    rss_max_kb = std::max(rss_max_kb, daemon->vm_rss_kb());
    std::this_thread::sleep_for(100ms);
  }
  flooding = false;
  flood.join();
  std::sort(latencies_ms.begin(), latencies_ms.end());
  const double median_ms = latencies_ms[latencies_ms.size() / 2];
  const double max_ms = latencies_ms.back();

  // Let the daemon drain what is left in the pty, then count.
  json after;
  wait_until(
      [&] {
        after = daemon->status()["counters"];
        return after["bytes_in"].get<std::uint64_t>() >=
               before["bytes_in"].get<std::uint64_t>() + garbage_bytes;
      },
      10s);
  const auto grew = [&](const char* counter) {
    return after[counter].get<std::uint64_t>() - before[counter].get<std::uint64_t>();
  };
  std::cout << "[ figures  ] flood: " << static_cast<double>(garbage_bytes.load()) / 1e6
            << " MB of garbage in 5 s; "
            << "bytes_discarded +" << grew("bytes_discarded") << ", bad_crc +" << grew("bad_crc")
            << ", bad_header +" << grew("bad_header") << ", frames_ok +" << grew("frames_ok")
            << "; RSS " << rss_before_kb << " -> max " << rss_max_kb << " kB; /status "
            << latencies_ms.size() << " polls, median " << median_ms << " ms, max " << max_ms
            << " ms\n";
  EXPECT_EQ(unanswered, 0);
  EXPECT_LT(max_ms, 2000.0) << "/status stalled during the flood";
  EXPECT_GT(garbage_bytes.load(), 1'000'000u) << "the flood was too weak to test anything";
  EXPECT_EQ(after["bytes_in"].get<std::uint64_t>() - before["bytes_in"].get<std::uint64_t>(),
            garbage_bytes.load())
      << "the daemon did not read everything the flood wrote";
  // Random bytes are almost all dropped while resyncing; a few CRC/header rejects come from
  // bytes that happened to look like a frame start.
  EXPECT_GT(grew("bytes_discarded"), garbage_bytes / 2);
  EXPECT_GT(grew("bad_crc") + grew("bad_header"), 0u);
  EXPECT_LT(rss_max_kb, rss_before_kb + kRssGrowthLimitKb);

  // After the flood, real frames decode again (the decoder resyncs on the first good frame).
  // Garbage may, very rarely, have produced a valid-looking frame: count from here.
  const std::uint64_t samples_after_flood = session_samples(*daemon);
  bridge.send(pty, 50);
  EXPECT_TRUE(wait_until([&] { return session_samples(*daemon) == samples_after_flood + 50; }, 5s))
      << daemon->status().dump();
  expect_clean_exit(*daemon);
}

}  // namespace
}  // namespace magcal::faults
