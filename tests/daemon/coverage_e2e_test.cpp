// One coverage definition in magcald: /status session.coverage (which auto-stop reads), the live
// fit's, the result's and the session history's are the same regions for the same session, also
// while samples keep coming and after a restart. The real daemon binary reads a real pty (the
// test plays the bridge) or its built-in simulator.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <string>
#include <vector>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "magcal/sim/simulator.hpp"
#include "sim_bridge.hpp"

using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// An 80-degree cap of the simulated device's default truth: half the sphere or so, where raw
// directions around a sphere fit's centre and the calibrated ones disagree the most.
std::vector<std::uint8_t> cap_frames(int count) {
  return Bridge(magcal::sim::parse_sim_spec("rate=0,seed=21,cap=80")).frames(count);
}

// The parts of a coverage object that say which regions were hit.
json regions(const json& coverage) {
  return {{"fraction", coverage.at("fraction")},
          {"regions_hit", coverage.at("regions_hit")},
          {"hit", coverage.at("hit")}};
}

}  // namespace

TEST(Coverage, StatusLiveFitResultAndHistoryCountTheSameRegions) {
  TempDir state("magcal-coverage");
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  constexpr int kFrames = 2000;
  pty.write(cap_frames(kFrames));

  // While collecting: once the live fit has seen every sample, /status's session coverage is
  // the live fit's, in one reading of /status.
  json status;
  ASSERT_TRUE(wait_until(
      [&] {
        status = daemon->status();
        return status["live_fit"].is_object() && status["live_fit"]["samples"] == kFrames;
      },
      60s))
      << status.dump();
  ASSERT_TRUE(status["live_fit"]["coverage"].is_object()) << status["live_fit"].dump();
  EXPECT_EQ(regions(status["session"]["coverage"]), regions(status["live_fit"]["coverage"]));
  const double fraction = status["live_fit"]["coverage"]["fraction"].get<double>();
  EXPECT_GT(fraction, 0.2);  // a cap: some of the sphere, not all of it
  EXPECT_LT(fraction, 0.9);

  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json result = regions(fitted.json()["coverage"]);
  EXPECT_EQ(regions(daemon->status()["session"]["coverage"]), result);
  EXPECT_EQ(regions(daemon->get("/sessions/" + id).json()["coverage"]), result);
  const json history = daemon->get("/sessions").json()["sessions"];
  ASSERT_EQ(history.size(), 1u);
  EXPECT_EQ(regions(history[0]["coverage"]), result);

  // The history read back by a restarted daemon says the same.
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(20s).has_value());
  daemon = daemon_on(pty.slave_path(), {}, state.path());
  EXPECT_EQ(regions(daemon->get("/sessions/" + id).json()["coverage"]), result);
  EXPECT_EQ(regions(daemon->get("/sessions/" + id + "/result").json()["coverage"]), result);
}

// While samples keep coming (the live fit a snapshot behind them), one /status reads the same
// regions in session.coverage and live_fit.coverage; auto-stop stops on that figure, and the
// stopped session shows the live fit it stopped on.
TEST(Coverage, WhileCollectingAndAtAutoStopTheSessionShowsItsLiveFitsCoverage) {
  DaemonConfig config;
  config.args = {"--device", "sim:rate=160,seed=5"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_EQ(daemon.post("/start").status, 201);
  json status;
  const auto live_fit_behind = [&] {
    status = daemon.status();
    const json& live = status["live_fit"];
    return live.is_object() && live.contains("coverage") &&
           live["session_id"] == status["session"]["id"] &&
           status["session"]["samples"].get<int>() > live["samples"].get<int>();
  };
  for (int reading = 0; reading < 3; ++reading) {
    ASSERT_TRUE(wait_until(live_fit_behind, 60s)) << status.dump();
    EXPECT_EQ(status["session"]["coverage"]["source"], "live_fit");
    EXPECT_EQ(regions(status["session"]["coverage"]), regions(status["live_fit"]["coverage"]))
        << "session " << status["session"]["samples"] << " samples, live fit "
        << status["live_fit"]["samples"];
  }
  ASSERT_EQ(daemon.post("/stop").status, 200);

  ASSERT_EQ(daemon.post("/start", R"({"auto_stop_coverage": 0.5})").status, 201);
  ASSERT_TRUE(wait_until(
      [&] {
        status = daemon.status();
        return status["session"]["state"] == "stopped";
      },
      60s))
      << status.dump();
  EXPECT_EQ(status["session"]["stop_reason"], "coverage");
  EXPECT_EQ(status["live_fit"]["session_id"], status["session"]["id"]);
  EXPECT_EQ(regions(status["session"]["coverage"]), regions(status["live_fit"]["coverage"]));
  EXPECT_GE(status["session"]["coverage"]["fraction"].get<double>(), 0.5);
  // The figure the live fit's LOW_COVERAGE check (and so ready_to_stop) reads, too.
  json low_coverage;
  for (const json& check : status["live_fit"]["quality"]["checks"])
    if (check["code"] == "LOW_COVERAGE") low_coverage = check;
  ASSERT_TRUE(low_coverage.is_object()) << status["live_fit"].dump();
  EXPECT_EQ(low_coverage["value"], status["session"]["coverage"]["fraction"]);
}
