// A session's rate_hz is the rate its samples came at while they came: not diluted by the time
// a device was unplugged before the stop, and the same after magcald died mid-session and came
// back. The real daemon binary, a real pty played by the test, and the built-in simulator.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <string>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "sim_bridge.hpp"
#include "temp_dir.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// Seconds between two of the session object's times ("...T08:30:00.125Z" or whole seconds).
double seconds_between(const std::string& from, const std::string& to) {
  const auto seconds_of = [](const std::string& text) {
    // hh:mm:ss[.mmm] after the 'T'; the tests' sessions do not cross midnight.
    const std::size_t t = text.find('T');
    return std::stod(text.substr(t + 1, 2)) * 3600 + std::stod(text.substr(t + 4, 2)) * 60 +
           std::stod(text.substr(t + 7, text.size() - t - 8));
  };
  return seconds_of(to) - seconds_of(from);
}

// rate_hz as the session object's own figures give it: the samples after the first, over the
// time from the first sample's arrival to the last's.
double rate_from_its_times(const json& session) {
  return (session["samples"].get<double>() - 1) /
         seconds_between(session["first_sample_at"], session["last_sample_at"]);
}

}  // namespace

TEST(Rate, AnUnpluggedDevicesSessionReadsTheRateItsSamplesCameAt) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(7);
  {
    Streamer streamer(bridge, pty.master_fd(), 75);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) >= 150; }, 30s));
  }
  pty.close_master();  // unplugged two seconds in
  ASSERT_TRUE(wait_until([&] { return !connected(*daemon); }, 10s)) << daemon->log_text();
  // The session goes on collecting nothing for 4 s more by the daemon's own clock: stopped_at
  // is written in whole seconds (uptime_s in tenths), so the gap it shows can be up to 1.1 s
  // short of the real one, and 2 s must still show.
  const double unplugged = daemon->status()["uptime_s"].get<double>();
  ASSERT_TRUE(
      wait_until([&] { return daemon->status()["uptime_s"].get<double>() >= unplugged + 4; }, 30s));
  const auto stopped = daemon->post("/stop");
  ASSERT_EQ(stopped.status, 200) << stopped.body;
  const json session = stopped.json();
  const double rate = session["rate_hz"].get<double>();
  // The bridge's 75 Hz, not the ~25 Hz of 150 samples over the 6 s the session lasted.
  EXPECT_NEAR(rate, 75, 7.5) << session.dump();
  EXPECT_NEAR(rate, rate_from_its_times(session), 0.01 * rate) << session.dump();
  EXPECT_GE(seconds_between(session["last_sample_at"], session["stopped_at"]), 2.0)
      << "the stop came seconds after the last sample: " << session.dump();
}

TEST(Rate, ASessionRecoveredAfterACrashReadsTheRateItReadWhileCollecting) {
  TempDir state("magcal-rate");
  DaemonConfig config;
  config.args = {"--device", "sim:rate=160"};
  config.state_dir = state.path();
  auto daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) >= 480; }, 60s));
  const json collecting = daemon->status()["session"];
  const double before = collecting["rate_hz"].get<double>();
  EXPECT_NEAR(before, rate_from_its_times(collecting), 0.01 * before) << collecting.dump();
  daemon->kill9();  // mid-session: recovered as daemon_restart

  daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  const json recovered = daemon->get("/sessions/" + id).json();
  ASSERT_EQ(recovered["stop_reason"], "daemon_restart") << recovered.dump();
  const double after = recovered["rate_hz"].get<double>();
  // Within 2 %: a session of 3 s over whole seconds was up to a third off.
  EXPECT_NEAR(after, before, 0.02 * before) << collecting.dump() << "\n" << recovered.dump();
  EXPECT_NEAR(after, rate_from_its_times(recovered), 0.01 * after) << recovered.dump();
  EXPECT_EQ(recovered["first_sample_at"], collecting["first_sample_at"]);

  // Read back once more, after an orderly stop, it says the same.
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(20s).has_value());
  daemon = std::make_unique<DaemonProcess>(config);
  start_healthy(*daemon);
  EXPECT_EQ(daemon->get("/sessions/" + id).json()["rate_hz"], recovered["rate_hz"]);
}
