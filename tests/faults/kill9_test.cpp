// kill -9 at random moments of a collection, 20 times on one state dir: every restart must come
// up with every session readable and, of the session that was collecting, all samples the
// daemon had acknowledged (/status) at least a second before the kill — exactly the first N
// frames sent, no hole, no torn or foreign line.
#include <algorithm>
#include <optional>
#include <random>

#include "fault_support.hpp"

namespace magcal::faults {
namespace {

constexpr int kKills = 20;
constexpr double kRateHz = 200;
// samples.csv is fdatasync'd every 0.5 s (daemon/README.md); one second allows a late tick.
constexpr std::uint64_t kOneSecondOfSamples = static_cast<std::uint64_t>(kRateHz);
// Frames the pty and the streamer thread may hold between "written" and "read by the daemon".
constexpr std::uint64_t kInFlightSlack = 20;

struct Acknowledged {
  Clock::time_point at;
  std::uint64_t samples = 0;
};

std::size_t samples_file_lines(const fs::path& file) {
  const std::string text = read_text(file);
  return static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n'));
}

// What a killed round left for the next start-up to serve.
struct KilledSession {
  std::string id;
  std::vector<Reading> sent;  // every frame written into the pty during the session
  std::uint64_t acknowledged_a_second_before = 0;  // /status samples at least 1 s before the kill
  std::uint64_t last_acknowledged = 0;             // the last /status samples before the kill
};

TEST(Kill9, TwentyRandomKillsLoseAtMostTheLastSecondAndNeverBlockStartUp) {
  TempDir state("magcal-kill9");
  PtyPair pty;
  DaemonConfig config;
  config.args = {"--device", pty.slave_path(), "--format", "binary", "--units", "counts"};
  config.state_dir = state.path();
  DaemonProcess daemon(config);
  Bridge bridge(41);
  std::mt19937 random(20261212);
  std::uniform_int_distribution<int> kill_after_ms(300, 1500);

  std::vector<std::pair<std::string, std::uint64_t>> recovered;  // id, samples; oldest first
  std::optional<KilledSession> killed;
  std::uint64_t worst_lost_vs_status = 0, worst_lost_vs_sent = 0;
  double worst_startup_s = 0;
  for (int round = 0; round <= kKills; ++round) {
    const auto starting = Clock::now();
    daemon.start();
    ASSERT_TRUE(daemon.wait_healthy()) << "round " << round << ": start-up blocked\n"
                                       << daemon.log_text();
    worst_startup_s =
        std::max(worst_startup_s, std::chrono::duration<double>(Clock::now() - starting).count());

    if (killed) {  // the session the kill interrupted
      const json session = daemon.status()["session"];
      ASSERT_TRUE(session.is_object()) << daemon.log_text();
      EXPECT_EQ(session["id"], killed->id);
      EXPECT_EQ(session["state"], "stopped");
      EXPECT_EQ(session["stop_reason"], "daemon_restart");
      const auto samples = session["samples"].get<std::uint64_t>();
      const auto served = parse_samples_csv(daemon.get("/samples").body);
      EXPECT_EQ(served.size(), samples);
      EXPECT_TRUE(is_prefix(served, killed->sent))
          << "round " << round << ": the samples are not the frames sent";
      const std::uint64_t sent = killed->sent.size();
      EXPECT_GE(samples, killed->acknowledged_a_second_before)
          << "round " << round << ": lost samples acknowledged more than 1 s before the kill";
      EXPECT_GE(samples + kOneSecondOfSamples + kInFlightSlack, sent)
          << "round " << round << ": more than a second of samples lost (" << sent << " sent, "
          << samples << " recovered)";
      worst_lost_vs_status =
          std::max(worst_lost_vs_status,
                   killed->last_acknowledged - std::min(samples, killed->last_acknowledged));
      worst_lost_vs_sent = std::max(worst_lost_vs_sent, sent - std::min(samples, sent));
      recovered.emplace_back(killed->id, samples);
      killed.reset();
    }
    // Every session of the earlier rounds is there, readable, with the samples it recovered,
    // and its file holds exactly those (header + one line each; a torn last line has no '\n').
    const json sessions = daemon.get("/sessions").json();
    ASSERT_TRUE(sessions.is_object()) << daemon.log_text();
    ASSERT_EQ(sessions["sessions"].size(), recovered.size()) << sessions.dump();
    for (const auto& [id, samples] : recovered) {
      const auto one = daemon.get("/sessions/" + id);
      ASSERT_EQ(one.status, 200) << id;
      EXPECT_EQ(one.json()["samples"], samples) << id;
      EXPECT_EQ(one.json()["state"], "stopped") << id;
      EXPECT_EQ(samples_file_lines(state.path() / "sessions" / id / "samples.csv"), samples + 1)
          << id;
    }
    const json storage = daemon.status()["storage"];
    EXPECT_EQ(storage["ok"], true) << storage.dump();
    EXPECT_EQ(storage["set_aside"].size(), 0u) << storage.dump();
    if (round == kKills) break;

    // A session collecting at 200 Hz, /status polled every 50 ms, kill -9 at a random moment.
    ASSERT_TRUE(wait_until([&] { return connected(daemon); }, 5s));
    const auto started = daemon.post("/start", R"({"label": "kill9"})");
    ASSERT_EQ(started.status, 201) << started.body;
    KilledSession session{started.json()["id"].get<std::string>(), {}, 0, 0};
    bridge.clear_sent();
    Streamer streamer(bridge, pty.master_fd(), kRateHz);
    const auto kill_at = Clock::now() + std::chrono::milliseconds(kill_after_ms(random));
    std::vector<Acknowledged> acknowledged;
    while (Clock::now() < kill_at) {
      const std::uint64_t samples = session_samples(daemon);
      acknowledged.push_back({Clock::now(), samples});
      std::this_thread::sleep_for(std::min<Clock::duration>(50ms, kill_at - Clock::now()));
    }
    const auto killed_at = Clock::now();
    daemon.kill9();
    streamer.stop();
    session.sent = bridge.sent();
    for (const auto& a : acknowledged) {
      if (a.at <= killed_at - 1s) session.acknowledged_a_second_before = a.samples;
      session.last_acknowledged = a.samples;
    }
    killed = std::move(session);
  }
  std::cout << "[ figures  ] " << kKills << " kill -9 at 200 Hz, 0.3-1.5 s into a session: "
            << "worst loss " << worst_lost_vs_status << " samples vs the last /status ("
            << 1000.0 * static_cast<double>(worst_lost_vs_status) / kRateHz << " ms), "
            << worst_lost_vs_sent << " vs frames written ("
            << 1000.0 * static_cast<double>(worst_lost_vs_sent) / kRateHz
            << " ms); slowest start-up " << worst_startup_s << " s\n";
}

}  // namespace
}  // namespace magcal::faults
