// Rig integration end to end: the real magcald (its built-in simulated bridge) and the real
// `magcal` binary. Acceptance is judged on what the simulator's sensor really gives; the limits
// (rig_limits.hpp) are wide enough for any healthy rotation and far from what a cap or heavy
// noise gives.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <httplib.h>

#include "daemon_harness.hpp"
#include "help_text.hpp"
#include "linked_tty.hpp"
#include "magcal/protocol/frame.h"
#include "process_run.hpp"
#include "rig_limits.hpp"
#include "sim_bridge.hpp"
#include "text_files.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

std::unique_ptr<DaemonProcess> rig_daemon(const std::string& device, const fs::path& config,
                                          fs::path state_dir = {},
                                          const std::vector<std::string>& extra = {}) {
  DaemonConfig c;
  c.args = {"--device", device, "--config", config.string()};
  c.args.insert(c.args.end(), extra.begin(), extra.end());
  c.state_dir = std::move(state_dir);
  auto daemon = std::make_unique<DaemonProcess>(c);
  daemon->start();
  EXPECT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  return daemon;
}

// Starts a session of `samples` samples and waits until it has stopped by itself.
std::string collect(DaemonProcess& daemon, int samples) {
  const auto started = daemon.post("/start", R"({"max_samples": )" + std::to_string(samples) + "}");
  EXPECT_EQ(started.status, 201) << started.body;
  const std::string id = started.json().value("id", std::string());
  EXPECT_TRUE(wait_until([&] { return daemon.status().value("state", "") == "stopped"; }, 90s))
      << daemon.log_text();
  return id;
}

bool names(const std::vector<std::string>& list, const std::string& name) {
  return std::find(list.begin(), list.end(), name) != list.end();
}

class Rig : public ::testing::Test {
 protected:
  void SetUp() override { write_text(config(), kRigLimits); }
  fs::path config() const { return dir_.path() / "magcald.conf"; }
  TempDir dir_{"magcal-rig"};
};

}  // namespace

TEST_F(Rig, AHealthyRotationPassesTheConfiguredLimitsAndTheResultIsStoredWithIt) {
  auto daemon = rig_daemon("sim:rate=500,seed=3", config());
  const std::string id = collect(*daemon, 2000);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json acceptance = fitted.json()["acceptance"];
  EXPECT_TRUE(acceptance["pass"]) << acceptance.dump(2);
  EXPECT_EQ(acceptance["checks"].size(), 6u);         // every limit of the [acceptance] section
  EXPECT_EQ(fitted.json()["bridge"]["kind"], "sim");  // which bridge, in the result
  const auto stored = daemon->get("/sessions/" + id + "/result");
  EXPECT_EQ(stored.json()["acceptance"], acceptance);

  // A request's limits override the config's, key by key.
  const auto strict = daemon->post("/fit", R"({"acceptance": {"coverage_min": 1.0}})");
  ASSERT_EQ(strict.status, 200) << strict.body;
  EXPECT_FALSE(strict.json()["acceptance"]["pass"]);
  EXPECT_EQ(failing_checks(strict.json()["acceptance"]), std::vector<std::string>{"coverage_min"});
  const std::string metrics = daemon->get("/metrics").body;
  EXPECT_NE(metrics.find("\nmagcal_acceptance_passed_total 1\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("\nmagcal_acceptance_failed_total 1\n"), std::string::npos);
  // A bad limit is a 400 naming it, and no fit is stored.
  const auto bad = daemon->post("/fit", R"({"acceptance": {"coverage": 0.5}})");
  EXPECT_EQ(bad.status, 400);
  EXPECT_NE(bad.json()["error"]["message"].get<std::string>().find("coverage"), std::string::npos);
}

TEST_F(Rig, ASmallCapFailsOnCoverageAndTheCheckIsNamed) {
  auto daemon = rig_daemon("sim:rate=500,seed=4,cap=35", config());
  collect(*daemon, 2000);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json acceptance = fitted.json()["acceptance"];
  EXPECT_FALSE(acceptance["pass"]);
  EXPECT_TRUE(names(failing_checks(acceptance), "coverage_min")) << acceptance.dump(2);
}

TEST_F(Rig, StrongNoiseFailsOnTheSpreadAndTheCheckIsNamed) {
  // 85 counts of noise on the 523-count field (48 uT at 1090 LSB/G): a spread of ~16 %.
  auto daemon = rig_daemon("sim:rate=500,seed=5,noise=85", config());
  collect(*daemon, 2000);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json acceptance = fitted.json()["acceptance"];
  EXPECT_FALSE(acceptance["pass"]);
  EXPECT_TRUE(names(failing_checks(acceptance), "radius_std_max")) << acceptance.dump(2);
}

TEST_F(Rig, VerifyPassesWithTheUnitsOwnCalibrationAndFailsWithAnotherUnits) {
  const fs::path state = dir_.path() / "state";
  fs::create_directories(state);
  std::string calibrated, verified;
  {
    auto daemon = rig_daemon("sim:rate=500,seed=6", config(), state);
    EXPECT_EQ(daemon->post("/verify", R"({"calibration": "latest"})").status, 404);
    calibrated = collect(*daemon, 2000);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    verified = collect(*daemon, 2000);  // the second rotation
    const auto v = daemon->post("/verify", R"({"calibration": ")" + calibrated + R"("})");
    ASSERT_EQ(v.status, 200) << v.body;
    const json body = v.json();
    EXPECT_EQ(body["kind"], "verification");
    EXPECT_EQ(body["session_id"], verified);
    EXPECT_EQ(body["calibration_source"]["session_id"], calibrated);
    EXPECT_TRUE(body["acceptance"]["pass"]) << body.dump(2);
    EXPECT_LT(body["residuals"]["rms"].get<double>(), 0.04);
    // "latest" is the same calibration here.
    EXPECT_EQ(daemon->post("/verify", R"({"calibration": "latest"})")
                  .json()["calibration_source"]["session_id"],
              calibrated);
    // Stored with the session.
    const json file = json::parse(read_text(state / "sessions" / verified / "verification.json"));
    EXPECT_EQ(file["verification"]["session_id"], verified);
    // Bad requests.
    EXPECT_EQ(daemon->post("/verify").status, 400);
    EXPECT_EQ(daemon->post("/verify", R"({"calibration": 3})").status, 400);
    EXPECT_EQ(daemon->post("/verify", R"({"calibration": "nope"})").status, 404);
    EXPECT_EQ(daemon->post("/verify", R"({"calibration": "latest", "extra": 1})").status, 400);
  }
  // Another unit: its hard iron is 12.3 uT (a quarter of the field) away on x, the simulator's
  // default otherwise.
  const fs::path truth = dir_.path() / "other-unit.json";
  write_text(truth, R"({"hard_iron_ut": [-0.7, -43.1, -7.9]})");
  auto daemon = rig_daemon("sim:rate=500,seed=7,truth=" + truth.string(), config(), state);
  collect(*daemon, 2000);
  const auto v = daemon->post("/verify", R"({"calibration": ")" + calibrated + R"("})");
  ASSERT_EQ(v.status, 200) << v.body;
  EXPECT_FALSE(v.json()["acceptance"]["pass"]);
  EXPECT_TRUE(names(failing_checks(v.json()["acceptance"]), "center_max"))
      << v.json()["acceptance"].dump(2);
}

namespace {
// The names of an acceptance's checks, in its order.
std::vector<std::string> check_names(const json& acceptance) {
  std::vector<std::string> out;
  for (const json& c : acceptance["checks"]) out.push_back(c["name"]);
  return out;
}
}  // namespace

// With no limits configured or asked, magcald judges a verification by `magcal verify`'s default
// limits, so another unit's calibration fails through the daemon as its files fail offline;
// limits a request names are merged over them, each overriding its default.
TEST_F(Rig, WithoutLimitsTheDaemonJudgesAVerificationByTheDefaultLimitsAsMagcalVerifyDoes) {
  write_text(config(), "");  // no [acceptance]
  const fs::path state = dir_.path() / "state";
  fs::create_directories(state);
  std::string calibrated;
  {
    auto daemon = rig_daemon("sim:rate=500,seed=8", config(), state);
    calibrated = collect(*daemon, 2000);
    ASSERT_EQ(daemon->post("/fit").status, 200);
  }
  // Another unit: hard iron 12.3 uT (a quarter of the field) off on x.
  const fs::path truth = dir_.path() / "other-unit.json";
  write_text(truth, R"({"hard_iron_ut": [-0.7, -43.1, -7.9]})");
  auto daemon = rig_daemon("sim:rate=500,seed=9,truth=" + truth.string(), config(), state);
  const std::string other = collect(*daemon, 2000);
  const std::string url = "http://127.0.0.1:" + std::to_string(daemon->port());
  const std::string body = json{{"calibration", calibrated}}.dump();

  const auto wrong = daemon->post("/verify", body);
  ASSERT_EQ(wrong.status, 200) << wrong.body;
  const json judged = wrong.json()["acceptance"];
  ASSERT_FALSE(wrong.json().contains("field_mismatch")) << wrong.body;
  EXPECT_FALSE(judged["pass"]) << judged.dump(2);
  EXPECT_TRUE(judged["default_limits"]) << judged.dump(2);
  EXPECT_EQ(check_names(judged), (std::vector<std::string>{"radius_std_max", "residual_rms_max"}));
  for (const json& c : judged["checks"]) EXPECT_EQ(c["limit"], 0.1) << c.dump();
  EXPECT_TRUE(names(failing_checks(judged), "residual_rms_max")) << judged.dump(2);
  const json stored = json::parse(read_text(state / "sessions" / other / "verification.json"));
  EXPECT_EQ(stored["verification"]["acceptance"], judged);

  // The same calibration and samples as files: magcal verify judges them alike.
  const fs::path result = dir_.path() / "result.json", samples = dir_.path() / "samples.csv";
  write_text(result, daemon->get("/sessions/" + calibrated + "/result").body);
  write_text(samples, daemon->get("/sessions/" + other + "/samples").body);
  const auto offline =
      run({MAGCAL_PATH, "verify", "--calibration", result.string(), samples.string()}, dir_.path());
  EXPECT_EQ(offline.exit_code, 4) << offline.err;
  const json offline_acceptance = json::parse(offline.out)["acceptance"];
  EXPECT_EQ(check_names(offline_acceptance), check_names(judged));
  EXPECT_EQ(failing_checks(offline_acceptance), failing_checks(judged));
  EXPECT_TRUE(offline_acceptance["default_limits"]) << offline.out;

  // magcal verify --daemon says what magcal verify says of the files, and exits 4 as it does.
  const auto remote =
      run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated}, dir_.path());
  EXPECT_EQ(remote.exit_code, 4) << remote.err;
  EXPECT_NE(remote.err.find("acceptance failed: residual_rms_max"), std::string::npos)
      << remote.err;
  EXPECT_NE(remote.err.find("session " + other + ": not verified: "), std::string::npos)
      << remote.err;
  EXPECT_NE(remote.err.find("radius_std_max=0.1,residual_rms_max=0.1"), std::string::npos)
      << remote.err;
  const std::string advice = "the calibration is another unit's";
  EXPECT_NE(offline.err.find(advice), std::string::npos) << offline.err;
  EXPECT_NE(remote.err.find(advice), std::string::npos) << remote.err;

  // A request's residual limit overrides that default, which it then passes; the spread's
  // default stays.
  const auto loose = daemon->post(
      "/verify",
      json{{"calibration", calibrated}, {"acceptance", {{"residual_rms_max", 0.5}}}}.dump());
  ASSERT_EQ(loose.status, 200) << loose.body;
  const json loose_acceptance = loose.json()["acceptance"];
  EXPECT_TRUE(loose_acceptance["pass"]) << loose.body;
  EXPECT_FALSE(loose_acceptance.contains("default_limits")) << loose.body;
  EXPECT_EQ(check_names(loose_acceptance),
            (std::vector<std::string>{"radius_std_max", "residual_rms_max"}));
  EXPECT_EQ(loose_acceptance["checks"][1]["limit"], 0.5) << loose.body;
  EXPECT_FALSE(loose_acceptance["checks"][1].contains("default")) << loose.body;
  EXPECT_TRUE(loose_acceptance["checks"][0]["default"]) << loose.body;
  // A coverage limit alone leaves the residual default in place: another unit still fails.
  const auto coverage = daemon->post(
      "/verify", json{{"calibration", calibrated}, {"acceptance", {{"coverage_min", 0.5}}}}.dump());
  ASSERT_EQ(coverage.status, 200) << coverage.body;
  EXPECT_FALSE(coverage.json()["acceptance"]["pass"]) << coverage.body;
  EXPECT_EQ(check_names(coverage.json()["acceptance"]),
            (std::vector<std::string>{"radius_std_max", "residual_rms_max", "coverage_min"}));
  EXPECT_EQ(failing_checks(coverage.json()["acceptance"]),
            std::vector<std::string>{"residual_rms_max"});
  // And through magcal verify --daemon: 0 for limits passed, 3 for limits of its own failed,
  // 4 for a default failed beside a limit of its own.
  const auto covered = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated,
                            "--accept", "coverage_min=0.5"},
                           dir_.path());
  EXPECT_EQ(covered.exit_code, 4) << covered.err;
  EXPECT_NE(covered.err.find("acceptance failed: residual_rms_max"), std::string::npos)
      << covered.err;
  const auto passed = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated,
                           "--accept", "residual_rms_max=0.5"},
                          dir_.path());
  EXPECT_EQ(passed.exit_code, 0) << passed.err;
  const auto failed = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated,
                           "--accept", "residual_rms_max=0.01"},
                          dir_.path());
  EXPECT_EQ(failed.exit_code, 3) << failed.err;
  EXPECT_EQ(failed.err.find("not verified"), std::string::npos) << failed.err;

  // magcal verify of the files alike: coverage_min alone fails on the residual default (4), an
  // explicit residual limit overrides it (0).
  const auto offline_coverage = run({MAGCAL_PATH, "verify", "--calibration", result.string(),
                                     "--accept", "coverage_min=0.5", samples.string()},
                                    dir_.path());
  EXPECT_EQ(offline_coverage.exit_code, 4) << offline_coverage.err;
  EXPECT_EQ(failing_checks(json::parse(offline_coverage.out)["acceptance"]),
            std::vector<std::string>{"residual_rms_max"});
  EXPECT_NE(offline_coverage.err.find(advice), std::string::npos) << offline_coverage.err;
  const auto offline_loose =
      run({MAGCAL_PATH, "verify", "--calibration", result.string(), "--accept",
           "coverage_min=0.5,residual_rms_max=0.5", samples.string()},
          dir_.path());
  EXPECT_EQ(offline_loose.exit_code, 0) << offline_loose.err;

  // This unit's own calibration passes the default limits.
  ASSERT_EQ(daemon->post("/fit").status, 200);
  const auto own = daemon->post("/verify", R"({"calibration": "latest"})");
  ASSERT_EQ(own.status, 200) << own.body;
  EXPECT_TRUE(own.json()["acceptance"]["pass"]) << own.body;
  EXPECT_TRUE(own.json()["acceptance"]["default_limits"]) << own.body;
  EXPECT_EQ(run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", "latest"}, dir_.path())
                .exit_code,
            0);
}

// A station's [acceptance] naming only coverage_min is merged over the default limits as a
// request's is: another unit's calibration fails on the residual default, through the daemon
// and through the same section given to magcal verify --accept.
TEST_F(Rig, AConfiguredCoverageMinAloneLeavesTheDefaultResidualCheckOfAVerification) {
  write_text(config(), "[acceptance]\ncoverage_min = 0.5\n");
  const fs::path state = dir_.path() / "state";
  fs::create_directories(state);
  std::string calibrated;
  {
    auto daemon = rig_daemon("sim:rate=500,seed=8", config(), state);
    calibrated = collect(*daemon, 2000);
    const auto fitted = daemon->post("/fit");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    // A fit has no default limits: the configured one is its only check.
    EXPECT_EQ(check_names(fitted.json()["acceptance"]), std::vector<std::string>{"coverage_min"});
  }
  // Another unit: hard iron 12.3 uT (a quarter of the field) off on x.
  const fs::path truth = dir_.path() / "other-unit.json";
  write_text(truth, R"({"hard_iron_ut": [-0.7, -43.1, -7.9]})");
  auto daemon = rig_daemon("sim:rate=500,seed=9,truth=" + truth.string(), config(), state);
  const std::string other = collect(*daemon, 2000);

  const auto wrong = daemon->post("/verify", json{{"calibration", calibrated}}.dump());
  ASSERT_EQ(wrong.status, 200) << wrong.body;
  const json judged = wrong.json()["acceptance"];
  EXPECT_FALSE(judged["pass"]) << judged.dump(2);
  EXPECT_FALSE(judged.contains("default_limits")) << judged.dump(2);
  EXPECT_EQ(check_names(judged),
            (std::vector<std::string>{"radius_std_max", "residual_rms_max", "coverage_min"}));
  EXPECT_EQ(failing_checks(judged), std::vector<std::string>{"residual_rms_max"});
  EXPECT_TRUE(judged["checks"][1]["default"]) << judged.dump(2);
  // A request's explicit residual limit overrides the default over the config's coverage_min.
  const auto loose = daemon->post(
      "/verify",
      json{{"calibration", calibrated}, {"acceptance", {{"residual_rms_max", 0.5}}}}.dump());
  ASSERT_EQ(loose.status, 200) << loose.body;
  EXPECT_TRUE(loose.json()["acceptance"]["pass"]) << loose.body;
  EXPECT_EQ(check_names(loose.json()["acceptance"]), check_names(judged));

  const fs::path result = dir_.path() / "result.json", samples = dir_.path() / "samples.csv";
  write_text(result, daemon->get("/sessions/" + calibrated + "/result").body);
  write_text(samples, daemon->get("/sessions/" + other + "/samples").body);
  const auto offline = run({MAGCAL_PATH, "verify", "--calibration", result.string(), "--accept",
                            config().string(), samples.string()},
                           dir_.path());
  EXPECT_EQ(offline.exit_code, 4) << offline.err;
  EXPECT_EQ(failing_checks(json::parse(offline.out)["acceptance"]), failing_checks(judged));
}

TEST_F(Rig, MagcalFitAcceptExitsZeroOnPassThreeOnFailTwoOnABadLimit) {
  const std::string capture = std::string(MAGCAL_TESTDATA_DIR) + "/bazhin-ellipsoid/mag_out.txt";
  const auto pass = run({MAGCAL_PATH, "fit", "--accept", config().string(), capture}, dir_.path());
  EXPECT_EQ(pass.exit_code, 0) << pass.err;
  EXPECT_TRUE(json::parse(pass.out)["acceptance"]["pass"]);
  // The public capture covers 83 % of the sphere.
  const auto fail = run(
      {MAGCAL_PATH, "fit", "--accept", "coverage_min=0.95,verdicts=good", capture}, dir_.path());
  EXPECT_EQ(fail.exit_code, 3);
  EXPECT_NE(fail.err.find("coverage_min"), std::string::npos) << fail.err;
  EXPECT_EQ(failing_checks(json::parse(fail.out)["acceptance"]),
            std::vector<std::string>{"coverage_min"});
  const auto bad = run({MAGCAL_PATH, "fit", "--accept", "coverage=1", capture}, dir_.path());
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("coverage"), std::string::npos);
  const auto missing = run({MAGCAL_PATH, "fit", "--accept", "no-such-file", capture}, dir_.path());
  EXPECT_EQ(missing.exit_code, 2);
}

TEST_F(Rig, LimitsNoUnitCouldPassAndRepeatedKeysAreRefusedByMagcalMagcaldAndPostFit) {
  const std::string capture = std::string(MAGCAL_TESTDATA_DIR) + "/bazhin-ellipsoid/mag_out.txt";
  // magcal fit --accept, as a list and as a file: exit 2 with the reason, no fit judged.
  const auto impossible =
      run({MAGCAL_PATH, "fit", "--accept", "coverage_min=5", capture}, dir_.path());
  EXPECT_EQ(impossible.exit_code, 2) << impossible.err;
  EXPECT_NE(impossible.err.find("coverage_min: 5 is not a number from 0 to 1"), std::string::npos)
      << impossible.err;
  const auto twice = run(
      {MAGCAL_PATH, "fit", "--accept", "coverage_min=0.5,coverage_min=0.9", capture}, dir_.path());
  EXPECT_EQ(twice.exit_code, 2) << twice.err;
  EXPECT_NE(twice.err.find("coverage_min is set twice"), std::string::npos) << twice.err;
  const fs::path file = dir_.path() / "limits.conf";
  write_text(file, "coverage_min = 0.5\ncoverage_min = 0.9\n");
  const auto twice_in_file =
      run({MAGCAL_PATH, "fit", "--accept", file.string(), capture}, dir_.path());
  EXPECT_EQ(twice_in_file.exit_code, 2) << twice_in_file.err;
  EXPECT_NE(twice_in_file.err.find("line 2: acceptance coverage_min is set twice"),
            std::string::npos)
      << twice_in_file.err;

  // magcald's [acceptance]: start-up stops with exit 2 and the file named.
  const fs::path conf = dir_.path() / "bad.conf";
  for (const auto& [section, reason] :
       {std::pair<std::string, std::string>{"coverage_min = 2\n",
                                            "coverage_min: 2 is not a number from 0 to 1"},
        {"radius_min = 1.1\nradius_max = 0.9\n",
         ": acceptance radius_min 1.1 is above radius_max 0.9"}}) {
    write_text(conf, "[acceptance]\n" + section);
    DaemonConfig c;
    c.args = {"--device", "sim", "--config", conf.string()};
    DaemonProcess refused(c);
    refused.start();
    const auto status = refused.wait_exit(30s);
    ASSERT_TRUE(status.has_value()) << section;
    EXPECT_EQ(WEXITSTATUS(*status), 2) << refused.log_text();
    EXPECT_NE(refused.log_text().find(conf.string()), std::string::npos) << refused.log_text();
    EXPECT_NE(refused.log_text().find(reason), std::string::npos) << refused.log_text();
  }

  // POST /fit: 400 naming the limit, and nothing is fitted or stored.
  auto daemon = rig_daemon("sim:rate=500,seed=8", config());
  collect(*daemon, 1000);
  const auto bad = daemon->post("/fit", R"({"acceptance": {"coverage_min": 5}})");
  EXPECT_EQ(bad.status, 400) << bad.body;
  EXPECT_NE(bad.body.find("coverage_min: 5 is not a number from 0 to 1"), std::string::npos)
      << bad.body;
  const auto crossed =
      daemon->post("/fit", R"({"acceptance": {"radius_min": 1.1, "radius_max": 0.9}})");
  EXPECT_EQ(crossed.status, 400) << crossed.body;
  EXPECT_NE(crossed.body.find("radius_min 1.1 is above radius_max 0.9"), std::string::npos)
      << crossed.body;
  EXPECT_EQ(daemon->get("/result").status, 404);
}

TEST_F(Rig, MagcalVerifyAppliesAStoredCalibrationToASecondRotation) {
  // Two rotations of one simulated unit, and a third of another (hard iron 12.3 uT off on x).
  const fs::path first = dir_.path() / "first.txt", second = dir_.path() / "second.txt",
                 other = dir_.path() / "other.txt", truth = dir_.path() / "other.json";
  write_text(truth, R"({"hard_iron_ut": [-0.7, -43.1, -7.9]})");
  for (const auto& [path, extra] :
       {std::pair{first, std::string("--seed=11")}, std::pair{second, std::string("--seed=12")},
        std::pair{other, "--truth=" + truth.string()}}) {
    ASSERT_EQ(run({MAGCAL_SIM_PATH, "--rate", "0", "--count", "2000", "--output", "/dev/null",
                   "--samples-out", path.string(), extra},
                  dir_.path())
                  .exit_code,
              0);
  }
  // Read as magcal-sim writes them: its header names the columns and their unit (counts).
  const fs::path result = dir_.path() / "result.json";
  const auto fitted = run({MAGCAL_PATH, "fit", first.string()}, dir_.path());
  ASSERT_EQ(fitted.exit_code, 0) << fitted.err;
  write_text(result, fitted.out);

  const auto good = run({MAGCAL_PATH, "verify", "--calibration", result.string(), "--accept",
                         config().string(), second.string()},
                        dir_.path());
  EXPECT_EQ(good.exit_code, 0) << good.err;
  EXPECT_TRUE(json::parse(good.out)["acceptance"]["pass"]);
  const auto wrong = run({MAGCAL_PATH, "verify", "--calibration", result.string(), "--accept",
                          config().string(), other.string()},
                         dir_.path());
  // The station's center_max fails, and so does the residual default beside its limits: 4, the
  // calibration being another unit's.
  EXPECT_EQ(wrong.exit_code, 4) << wrong.err;
  EXPECT_NE(wrong.err.find("center_max"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("residual_rms_max"), std::string::npos) << wrong.err;
  // Without limits the default ones judge (residual_rms_max 0.1 of the field: the other unit's
  // hard iron is 0.26 of it off), exit 4; a result without a calibration is an input error.
  const auto unlimited =
      run({MAGCAL_PATH, "verify", "--calibration", result.string(), other.string()}, dir_.path());
  EXPECT_EQ(unlimited.exit_code, 4) << unlimited.err;
  EXPECT_NE(unlimited.err.find("not verified"), std::string::npos) << unlimited.err;
  EXPECT_EQ(
      run({MAGCAL_PATH, "verify", "--calibration", result.string(), second.string()}, dir_.path())
          .exit_code,
      0);
  write_text(dir_.path() / "not-a-result.json", R"({"error": {"code": "TOO_FEW_SAMPLES"}})");
  const auto refused = run({MAGCAL_PATH, "verify", "--calibration",
                            (dir_.path() / "not-a-result.json").string(), second.string()},
                           dir_.path());
  EXPECT_EQ(refused.exit_code, 2);
  EXPECT_NE(refused.err.find("calibration"), std::string::npos);
}

namespace {
std::vector<std::string> rig_run(const DaemonProcess& daemon, std::vector<std::string> extra) {
  std::vector<std::string> args = {MAGCAL_PATH, "run", "--daemon",
                                   "http://127.0.0.1:" + std::to_string(daemon.port())};
  args.insert(args.end(), extra.begin(), extra.end());
  return args;
}
}  // namespace

TEST_F(Rig, MagcalRunPassesAHealthyUnitVerifiedOnASecondRotationAndWritesTheExport) {
  auto daemon = rig_daemon("sim:rate=500,seed=21", config());
  const fs::path exported = dir_.path() / "unit.px4";
  const auto r =
      run(rig_run(*daemon, {"--label", "unit 1", "--until-coverage", "0.8", "--timeout", "60",
                            "--verify", "--export", "px4", "--output", exported.string()}),
          dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json verification = json::parse(r.out);
  EXPECT_EQ(verification["kind"], "verification");
  EXPECT_TRUE(verification["acceptance"]["pass"]);
  EXPECT_NE(read_text(exported).find("CAL_MAG0_XOFF"), std::string::npos);
  // Not a terminal: plain progress lines.
  EXPECT_NE(r.err.find("coverage "), std::string::npos);
  EXPECT_EQ(r.err.find('\r'), std::string::npos);
  const json sessions = daemon->get("/sessions").json()["sessions"];
  ASSERT_EQ(sessions.size(), 2u);
  EXPECT_EQ(sessions[0]["label"], "unit 1");
}

TEST_F(Rig, MagcalRunExitsThreeWhenTheUnitFailsAndNamesTheCheck) {
  auto daemon = rig_daemon("sim:rate=500,seed=22,cap=35", config());
  // The cap never reaches the coverage asked for: the timeout stops the rotation.
  const auto r =
      run(rig_run(*daemon, {"--until-coverage", "0.9", "--timeout", "4", "--quiet"}), dir_.path());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("coverage_min"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find(" samples "), std::string::npos);  // --quiet: no progress lines
  EXPECT_EQ(daemon->status()["state"], "stopped");
}

// No acceptance limits anywhere: the fit's own verdict decides, so a small cap (verdict poor)
// is no pass; a full rotation (good or marginal) still is. The timeout that cut the rotation
// short is said, --quiet or not.
TEST_F(Rig, MagcalRunWithoutLimitsFailsAPoorVerdictAndSaysTheTimeoutCutTheRotation) {
  write_text(config(), "");
  auto capped = rig_daemon("sim:rate=500,seed=24,cap=30", config());
  const auto poor =
      run(rig_run(*capped, {"--until-coverage", "0.9", "--timeout", "3", "--quiet"}), dir_.path());
  EXPECT_EQ(poor.exit_code, 3) << poor.err;
  const json result = json::parse(poor.out);
  EXPECT_FALSE(result.contains("acceptance"));
  EXPECT_EQ(result["quality"]["verdict"], "poor");
  EXPECT_NE(poor.err.find("verdict is poor (no acceptance limits set)"), std::string::npos)
      << poor.err;
  EXPECT_NE(poor.err.find("the timeout (3 s) stopped the rotation"), std::string::npos) << poor.err;
  capped.reset();

  auto full = rig_daemon("sim:rate=500,seed=25", config(), dir_.path() / "full-state");
  const auto healthy =
      run(rig_run(*full, {"--until-coverage", "0.8", "--timeout", "60", "--quiet"}), dir_.path());
  EXPECT_EQ(healthy.exit_code, 0) << healthy.err;
  EXPECT_NE(json::parse(healthy.out)["quality"]["verdict"], "poor");
}

TEST_F(Rig, MagcalRunExitsOneWhenTheSamplesCannotBeFittedAndTwoWithoutADaemon) {
  auto daemon = rig_daemon("sim:rate=2,seed=23", config());
  const auto r = run(rig_run(*daemon, {"--timeout", "0.5", "--quiet"}), dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("cannot calibrate"), std::string::npos) << r.err;
  EXPECT_TRUE(json::parse(r.out)["error"]["code"].is_string());

  const auto unreachable =
      run({MAGCAL_PATH, "run", "--daemon", "http://127.0.0.1:1", "--quiet"}, dir_.path());
  EXPECT_EQ(unreachable.exit_code, 2);
  EXPECT_NE(unreachable.err.find("cannot reach"), std::string::npos) << unreachable.err;
  EXPECT_EQ(run({MAGCAL_PATH, "run"}, dir_.path()).exit_code, 2);
}

TEST_F(Rig, CtrlCStopsTheSessionCleanly) {
  auto daemon = rig_daemon("sim:rate=50,seed=24", config());
  const pid_t pid =
      spawn(rig_run(*daemon, {"--until-coverage", "1", "--timeout", "600"}), dir_.path());
  ASSERT_TRUE(wait_until([&] { return daemon->status().value("state", "") == "collecting"; }, 30s));
  kill(pid, SIGINT);
  const RunResult r = finish(pid, dir_.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("interrupted"), std::string::npos) << r.err;
  EXPECT_EQ(daemon->status()["state"], "stopped");
  EXPECT_EQ(daemon->get("/result").status, 404);  // no fit after an interrupt
}

// A trailing '/' on --daemon was read as part of the host and reported as "Connection" with the
// daemon up; a path, query or other scheme is a usage error naming the form, before any
// session; a daemon that is not there is said in words.
TEST_F(Rig, DaemonUrlTakesATrailingSlashRefusesAPathAndSaysInWordsWhatFailed) {
  auto daemon = rig_daemon("sim:rate=500,seed=21", config());
  const std::string url = "http://127.0.0.1:" + std::to_string(daemon->port());
  const auto ran = run({MAGCAL_PATH, "run", "--daemon", url + "/", "--until-coverage", "0.9",
                        "--timeout", "60", "--quiet"},
                       dir_.path());
  EXPECT_EQ(ran.exit_code, 0) << ran.err;
  const json result = json::parse(ran.out, nullptr, false);
  const std::string fitted = result.is_object() ? result.value("session_id", "") : "";
  EXPECT_FALSE(fitted.empty()) << ran.out;
  const auto verified =
      run({MAGCAL_PATH, "verify", "--daemon", url + "/", "--calibration", "latest"}, dir_.path());
  EXPECT_EQ(verified.exit_code, 0) << verified.err;
  EXPECT_EQ(json::parse(verified.out, nullptr, false)["calibration_source"]["session_id"], fitted)
      << verified.out;

  const auto sessions_before = daemon->get("/sessions").body;
  const std::vector<std::string> refused = {url + "/status", url + "/?x=1",
                                            "https://127.0.0.1:" + std::to_string(daemon->port()),
                                            "http://127.0.0.1:99999"};
  for (const std::string& bad : refused) {
    SCOPED_TRACE(bad);
    for (const auto& args : std::vector<std::vector<std::string>>{
             {MAGCAL_PATH, "run", "--daemon", bad, "--quiet"},
             {MAGCAL_PATH, "verify", "--daemon", bad, "--calibration", "latest"}}) {
      const auto r = run(args, dir_.path());
      EXPECT_EQ(r.exit_code, 2) << r.err;
      EXPECT_NE(r.err.find("--daemon '" + bad + "' is not http://HOST:PORT"), std::string::npos)
          << r.err;
      EXPECT_NE(r.err.find("--help` lists the options"), std::string::npos) << r.err;
    }
  }
  EXPECT_EQ(daemon->get("/sessions").body, sessions_before);

  const auto away =
      run({MAGCAL_PATH, "run", "--daemon", "http://127.0.0.1:1/", "--quiet"}, dir_.path());
  EXPECT_EQ(away.exit_code, 2) << away.err;
  EXPECT_NE(away.err.find("(POST /start: could not connect: nothing listens there"),
            std::string::npos)
      << away.err;
}

// An ssh link that drops hangs the run up (SIGHUP); a reader of its output that goes away
// breaks its pipe (SIGPIPE). Either once killed the run and left its session collecting, so
// the next run was refused ALREADY_COLLECTING.
TEST_F(Rig, AHungUpRunStopsItsSessionAndTheNextRunCanStart) {
  auto daemon = rig_daemon("sim:rate=50,seed=24", config());
  for (const int signal_number : {SIGHUP, SIGPIPE}) {
    SCOPED_TRACE(strsignal(signal_number));
    const pid_t pid =
        spawn(rig_run(*daemon, {"--until-coverage", "1", "--timeout", "600"}), dir_.path());
    ASSERT_TRUE(
        wait_until([&] { return daemon->status().value("state", "") == "collecting"; }, 30s));
    kill(pid, signal_number);
    const RunResult r = finish(pid, dir_.path());
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_NE(r.err.find("interrupted"), std::string::npos) << r.err;
    const json status = daemon->status();
    EXPECT_EQ(status["state"], "stopped") << status["session"].dump();
    EXPECT_EQ(status["session"]["stop_reason"], "requested") << status["session"].dump();
  }
  const auto next = daemon->post("/start", "{}");
  EXPECT_EQ(next.status, 201) << next.body;
}

// A run killed outright (SIGKILL, a crash) cannot stop its session: the session's duration_s,
// the run's --timeout and the margin --help names, stops it in the daemon. The timeout is long
// enough that the kill comes before the run's own /stop.
TEST_F(Rig, AKilledRunsSessionStopsByItselfAtTheRunsTimeoutAndItsMargin) {
  auto daemon = rig_daemon("sim:rate=50,seed=24", config());
  const pid_t pid =
      spawn(rig_run(*daemon, {"--until-coverage", "1", "--timeout", "3", "--quiet"}), dir_.path());
  ASSERT_TRUE(wait_until([&] { return daemon->status().value("state", "") == "collecting"; }, 30s));
  kill(pid, SIGKILL);
  EXPECT_EQ(finish(pid, dir_.path()).exit_code, 128 + SIGKILL);
  const json started = daemon->status()["session"];
  EXPECT_EQ(started["duration_s"], 8) << started.dump();
  const std::string help = words_of(run({MAGCAL_PATH, "run", "--help"}, dir_.path()).out);
  EXPECT_NE(help.find("duration_s is S + 5,"), std::string::npos) << help;
  ASSERT_TRUE(wait_until([&] { return daemon->status().value("state", "") == "stopped"; }, 60s))
      << daemon->status()["session"].dump();
  EXPECT_EQ(daemon->status()["session"]["stop_reason"], "duration");
}

namespace {
std::uint64_t metric_value(const DaemonProcess& daemon, const std::string& name) {
  const std::string text = daemon.get("/metrics").body;
  const auto at = text.find("\n" + name + " ");
  if (at == std::string::npos) return 0;
  return std::stoull(text.substr(at + name.size() + 2));
}
}  // namespace

TEST_F(Rig, TheHookRunsOncePerResultWithAFileOfThatResultRemovedAfterTheRun) {
  const fs::path hook = dir_.path() / "hook.sh", seen = dir_.path() / "seen.txt";
  write_text(hook, "#!/bin/sh\necho \"$1 $2\" >> " + seen.string() + "\n");
  fs::permissions(hook, fs::perms::owner_all);
  DaemonConfig c;
  c.args = {"--device",        "sim:rate=500,seed=31", "--config",
            config().string(), "--on-result",          hook.string() + " --station=3"};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  collect(daemon, 1500);
  ASSERT_EQ(daemon.post("/fit").status, 200);
  ASSERT_EQ(daemon.post("/fit").status, 200);
  ASSERT_TRUE(
      wait_until([&] { return metric_value(daemon, "magcal_result_hook_runs_total") == 2; }, 30s));
  ASSERT_TRUE(wait_until(
      [&] {
        const std::string text = read_text(seen);
        return std::count(text.begin(), text.end(), '\n') == 2;
      },
      30s));
  const fs::path dir = daemon.state_dir() / "on-result";
  EXPECT_EQ(read_text(seen), "--station=3 " + (dir / "1.json").string() + "\n--station=3 " +
                                 (dir / "2.json").string() + "\n");
  EXPECT_TRUE(wait_until([&] { return !fs::exists(dir / "2.json"); }, 30s));
  EXPECT_FALSE(fs::exists(dir / "1.json"));
  EXPECT_EQ(metric_value(daemon, "magcal_result_hook_failures_total"), 0u);
}

namespace {
// daemon/README.md's hook example: the ```sh block that starts with "#!/bin/sh" followed by the
// comment showing its call.
std::string readme_hook_script() {
  const std::string readme = read_text(MAGCAL_DAEMON_README);
  const std::string start = "```sh\n#!/bin/sh\n# /usr/local/bin/push-result ";
  const auto at = readme.find(start);
  if (at == std::string::npos) return {};
  const auto body = at + std::string("```sh\n").size();
  const auto end = readme.find("\n```", body);
  return end == std::string::npos ? std::string() : readme.substr(body, end + 1 - body);
}

// The arguments the script's comment calls it with, between the program and the file.
std::vector<std::string> documented_hook_args(const std::string& script) {
  const auto line_start = script.find("# /");
  std::istringstream line(
      script.substr(line_start + 2, script.find('\n', line_start) - line_start - 2));
  std::vector<std::string> words;
  for (std::string word; line >> word;) words.push_back(word);
  if (words.size() < 2) return {};
  return {words.begin() + 1, words.end() - 1};
}
}  // namespace

TEST_F(Rig, TheReadmeHookDeliversTheResultToAnHttpReceiverAndAFailingReceiverIsCounted) {
  std::string script = readme_hook_script();
  ASSERT_FALSE(script.empty()) << "no hook example in " << MAGCAL_DAEMON_README;
  const std::vector<std::string> args = documented_hook_args(script);
  ASSERT_FALSE(args.empty()) << script;
  // The receiver: the test's own HTTP server, answering 200 or, once told to, 503.
  httplib::Server receiver;
  std::mutex mutex;
  std::vector<std::string> bodies;
  std::atomic<int> reply_status{200};
  receiver.Post("/magcal", [&](const httplib::Request& request, httplib::Response& response) {
    const std::lock_guard<std::mutex> lock(mutex);
    bodies.push_back(request.body);
    response.status = reply_status;
  });
  const int port = receiver.bind_to_any_port("127.0.0.1");
  ASSERT_GT(port, 0);
  std::thread serving([&] { receiver.listen_after_bind(); });
  struct StopAndJoin {
    httplib::Server& server;
    std::thread& thread;
    ~StopAndJoin() {
      server.stop();
      thread.join();
    }
  } stop_and_join{receiver, serving};
  const std::string mes = "https://mes.example/magcal";
  const auto url_at = script.find(mes);
  ASSERT_NE(url_at, std::string::npos) << script;
  script.replace(url_at, mes.size(), "http://127.0.0.1:" + std::to_string(port) + "/magcal");
  const fs::path hook = dir_.path() / "push-result";
  write_text(hook, script);
  fs::permissions(hook, fs::perms::owner_all);
  std::string command = hook.string();
  for (const auto& arg : args) command += " " + arg;

  DaemonConfig c;
  c.args = {"--device",        "sim:rate=500,seed=36", "--config",
            config().string(), "--on-result",          command};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const auto started = daemon.post("/start", R"({"max_samples": 1500, "label": "unit 7"})");
  ASSERT_EQ(started.status, 201) << started.body;
  ASSERT_TRUE(wait_until([&] { return daemon.status().value("state", "") == "stopped"; }, 90s));
  const auto fitted = daemon.post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  // The run has ended once the daemon logs that the hook took the file.
  const std::string took = " took " + (daemon.state_dir() / "on-result" / "1.json").string();
  ASSERT_TRUE(wait_until([&] { return daemon.log_text().find(took) != std::string::npos; }, 30s))
      << daemon.log_text();
  {
    const std::lock_guard<std::mutex> lock(mutex);
    ASSERT_EQ(bodies.size(), 1u) << daemon.log_text();
    const json pushed = json::parse(bodies[0], nullptr, false);
    ASSERT_FALSE(pushed.is_discarded()) << "the hook posted '" << bodies[0] << "'";
    EXPECT_EQ(pushed["station"], "3");  // the value of the documented --station=3
    EXPECT_EQ(pushed["kind"], "fit");
    EXPECT_EQ(pushed["result_seq"], 1);
    EXPECT_EQ(pushed["session_id"], started.json()["id"]);
    EXPECT_EQ(pushed["label"], "unit 7");
    EXPECT_EQ(pushed["pass"], fitted.json()["acceptance"]["pass"]);
    EXPECT_TRUE(pushed["pass"].is_boolean()) << pushed.dump();
  }
  EXPECT_EQ(metric_value(daemon, "magcal_result_hook_failures_total"), 0u) << daemon.log_text();

  // An MES that refuses the result fails the run, so the fleet's alert sees it.
  reply_status = 503;
  ASSERT_EQ(daemon.post("/fit").status, 200);
  EXPECT_TRUE(wait_until(
      [&] { return metric_value(daemon, "magcal_result_hook_failures_total") == 1; }, 30s))
      << daemon.log_text();
  const std::lock_guard<std::mutex> lock(mutex);
  EXPECT_EQ(bodies.size(), 2u);
}

TEST_F(Rig, ARunFileLeftByAStoppedDaemonIsRemovedAtStartAndTheCutRunNamed) {
  const fs::path hook = dir_.path() / "hook.sh", state = dir_.path() / "state";
  write_text(hook, "#!/bin/sh\nexit 0\n");
  fs::permissions(hook, fs::perms::owner_all);
  fs::create_directories(state / "on-result");
  write_text(state / "on-result" / "7.json", "{\"kind\": \"fit\", \"result_seq\": 7}\n");
  fs::create_directory(state / "on-result" / "not-a-run");  // only files are run files
  DaemonConfig c;
  c.state_dir = state;
  c.args = {"--device",        "sim:rate=500,seed=35", "--config",
            config().string(), "--on-result",          hook.string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  EXPECT_FALSE(fs::exists(state / "on-result" / "7.json"));
  EXPECT_TRUE(fs::is_directory(state / "on-result" / "not-a-run"));
  // No result 7 was ever stored here, so the notice must not say it stays in /results.
  EXPECT_NE(daemon.log_text().find("removed 7.json: no result 7 is stored"), std::string::npos)
      << daemon.log_text();
  EXPECT_EQ(daemon.log_text().find("stays in /results"), std::string::npos) << daemon.log_text();
  // A run file of a result that is stored is a cut run, and its result is named as kept.
  collect(daemon, 1500);
  ASSERT_EQ(daemon.post("/fit").status, 200);
  ASSERT_TRUE(
      wait_until([&] { return daemon.log_text().find(" took ") != std::string::npos; }, 30s))
      << daemon.log_text();
  daemon.send_signal(SIGTERM);
  ASSERT_TRUE(daemon.wait_exit(30s).has_value());
  write_text(state / "on-result" / "1.json", "{\"kind\": \"fit\", \"result_seq\": 1}\n");
  write_text(state / "on-result" / "notes.json", "{}\n");
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  EXPECT_FALSE(fs::exists(state / "on-result" / "1.json"));
  EXPECT_NE(daemon.log_text().find("the hook's run for 1.json was cut by a stop of magcald; "
                                   "result 1 stays in /results"),
            std::string::npos)
      << daemon.log_text();
  EXPECT_NE(daemon.log_text().find("removed notes.json from "), std::string::npos)
      << daemon.log_text();
  daemon.send_signal(SIGTERM);
  ASSERT_TRUE(daemon.wait_exit(30s).has_value());
  // And a daemon started without a hook removes them as well: nothing else ever would.
  write_text(state / "on-result" / "8.json", "{}\n");
  DaemonConfig without = c;
  without.args = {"--device", "sim:rate=500,seed=35", "--config", config().string()};
  DaemonProcess plain(without);
  plain.start();
  ASSERT_TRUE(plain.wait_healthy()) << plain.log_text();
  EXPECT_FALSE(fs::exists(state / "on-result" / "8.json"));
}

TEST_F(Rig, ASlowHookSeesEachQuickFitOfItsOwnInOrder) {
  // The hook holds its first run until the test has made every fit, then copies each file it
  // is given: a file shared by the runs would show the newest fit to all of them. Each copy is
  // renamed into `out`, so a file there is whole when seen.
  const fs::path hook = dir_.path() / "hook.sh", go = dir_.path() / "go", out = dir_.path() / "out";
  fs::create_directories(out);
  write_text(hook, "#!/bin/sh\nwhile [ ! -e " + go.string() + " ]; do sleep 0.05; done\n" +
                       "cp \"$1\" " + out.string() + ".part && mv " + out.string() + ".part " +
                       out.string() + "/$(ls " + out.string() + " | wc -l).json\n");
  fs::permissions(hook, fs::perms::owner_all);
  DaemonConfig c;
  c.args = {"--device",        "sim:rate=500,seed=33", "--config",
            config().string(), "--on-result",          hook.string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const std::string id = collect(daemon, 1500);
  const std::vector<std::string> models = {"full", "diagonal", "offset"};
  for (const auto& model : models)
    ASSERT_EQ(daemon.post("/fit", R"({"model": ")" + model + R"("})").status, 200);
  write_text(go, "");
  ASSERT_TRUE(wait_until(
      [&] {
        return metric_value(daemon, "magcal_result_hook_runs_total") == 3 &&
               fs::exists(out / "2.json");
      },
      60s))
      << daemon.log_text();
  for (std::size_t i = 0; i < models.size(); ++i) {
    json seen = json::parse(read_text(out / (std::to_string(i) + ".json")));
    // The result as POST /fit returns it, with its kind and result_seq.
    EXPECT_EQ(seen["kind"], "fit");
    EXPECT_EQ(seen["result_seq"], i + 1);
    EXPECT_EQ(seen["calibration"]["model"], models[i]);
    EXPECT_EQ(seen["session_id"], id);
  }
  EXPECT_EQ(metric_value(daemon, "magcal_result_hook_failures_total"), 0u);
}

TEST_F(Rig, AHangingHookIsKilledAtItsTimeoutWithoutHoldingUpTheDaemon) {
  const fs::path hook = dir_.path() / "hang.sh";
  write_text(hook, "#!/bin/sh\nexec sleep 600\n");
  fs::permissions(hook, fs::perms::owner_all);
  DaemonConfig c;
  c.args = {"--device",    "sim:rate=500,seed=32", "--config", config().string(), "--on-result",
            hook.string(), "--on-result-timeout",  "1"};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  collect(daemon, 1500);
  ASSERT_EQ(daemon.post("/fit").status, 200);
  // While the hook hangs, the daemon keeps answering and collecting.
  EXPECT_EQ(daemon.get("/status").status, 200);
  EXPECT_EQ(daemon.post("/start", R"({"max_samples": 100})").status, 201);
  ASSERT_TRUE(wait_until(
      [&] { return metric_value(daemon, "magcal_result_hook_timeouts_total") == 1; }, 30s))
      << daemon.log_text();
  EXPECT_EQ(metric_value(daemon, "magcal_result_hook_failures_total"), 1u);
  EXPECT_NE(daemon.log_text().find("killed after"), std::string::npos);
  EXPECT_TRUE(wait_until([&] { return daemon.status().value("state", "") == "stopped"; }, 30s));
}

TEST_F(Rig, AHookThatIsNotAnAbsolutePathIsRefusedAtStartUp) {
  DaemonConfig c;
  c.args = {"--device", "sim", "--on-result", "push-result.sh"};
  DaemonProcess daemon(c);
  daemon.start();
  const auto status = daemon.wait_exit(30s);
  ASSERT_TRUE(status.has_value());
  EXPECT_EQ(WEXITSTATUS(*status), 2);
  EXPECT_NE(daemon.log_text().find("absolute"), std::string::npos) << daemon.log_text();
}

namespace {

// Waits until the daemon collects a session other than those in `seen`; its id, "" on timeout
// (not the id last polled, which may be one of `seen`).
std::string wait_for_new_session(const DaemonProcess& daemon, std::vector<std::string>& seen) {
  std::string id;
  const bool found = wait_until(
      [&] {
        const json s = daemon.status();
        if (s.value("state", "") != "collecting") return false;
        id = s["session"].value("id", "");
        return !id.empty() && !names(seen, id);
      },
      30s);
  if (!found) return "";
  seen.push_back(id);
  return id;
}

// Plays the bridge: sends `bridge`'s frames, fifty at a time, until session `id` has stopped
// (at its coverage target); false on timeout.
bool turn_until_stopped(const DaemonProcess& daemon, Bridge& bridge, PtyPair& pty,
                        const std::string& id) {
  return wait_until(
      [&] {
        const json session = daemon.status().value("session", json());
        if (session.value("id", "") == id && session.value("state", "") != "collecting")
          return true;
        bridge.send(pty, 50);
        return false;
      },
      60s);
}

// A `magcal run` whose bridge is the test: the daemon reads binary frames from `pty`, which the
// test writes with the bridges it chooses, rotation by rotation.
struct BridgedRun {
  PtyPair pty;
  std::unique_ptr<DaemonProcess> daemon;
  pid_t pid = -1;                 // the run, for finish()
  std::vector<std::string> seen;  // the run's sessions, in the order they started
};

// Starts `rig`'s daemon on its pty with `daemon_options`, and a run with `run_options` to
// coverage 0.8 whose timeout is far beyond the test: only the frames the test sends end a
// rotation, whatever the machine's load. Returns once the run's first session is collecting.
void start_bridged_run(BridgedRun& rig, const fs::path& config, const fs::path& scratch,
                       const std::vector<std::string>& daemon_options = {},
                       const std::vector<std::string>& run_options = {}) {
  std::vector<std::string> daemon_args = {"--format", "binary"};
  daemon_args.insert(daemon_args.end(), daemon_options.begin(), daemon_options.end());
  rig.daemon = rig_daemon(rig.pty.slave_path(), config, {}, daemon_args);
  ASSERT_TRUE(wait_until([&] { return connected(*rig.daemon); }, 10s)) << rig.daemon->log_text();
  std::vector<std::string> run_args = {"--until-coverage", "0.8", "--timeout", "600", "--quiet"};
  run_args.insert(run_args.end(), run_options.begin(), run_options.end());
  rig.pid = spawn(rig_run(*rig.daemon, run_args), scratch);
  ASSERT_FALSE(wait_for_new_session(*rig.daemon, rig.seen).empty()) << rig.daemon->log_text();
}

// Starts a bridged run whose daemon calls the device stale after half a second without a frame,
// so a silence is soon said, and sends `bridge`'s first 100 frames of the first rotation; what
// the bridge sends next is the test's.
void start_bridged_run_quick_to_stale(BridgedRun& rig, Bridge& bridge, const fs::path& config,
                                      const fs::path& scratch) {
  ASSERT_NO_FATAL_FAILURE(start_bridged_run(rig, config, scratch, {"--stale-after", "0.5"}));
  bridge.send(rig.pty, 100);
}

// Starts a bridged `magcal run --verify` and turns its calibration rotation with `calibration`
// until it stops at its coverage target; returns once the verification rotation is collecting,
// for the test to turn as it means to.
void start_bridged_verify_run(BridgedRun& rig, Bridge& calibration, const fs::path& config,
                              const fs::path& scratch) {
  ASSERT_NO_FATAL_FAILURE(start_bridged_run(rig, config, scratch, {}, {"--verify"}));
  ASSERT_TRUE(turn_until_stopped(*rig.daemon, calibration, rig.pty, rig.seen.back()))
      << rig.daemon->status().dump();
  ASSERT_FALSE(wait_for_new_session(*rig.daemon, rig.seen).empty()) << rig.daemon->log_text();
}
}  // namespace

namespace {
// A hook that starts a child, writes the child's pid to `child_pid` and waits for it: a shell
// whose children a kill of the shell alone would leave running.
void write_hook_with_child(const fs::path& hook, const fs::path& child_pid) {
  write_text(hook, "#!/bin/sh\nsleep 600 &\necho $! > " + child_pid.string() + ".tmp\nmv " +
                       child_pid.string() + ".tmp " + child_pid.string() + "\nwait\n");
  fs::permissions(hook, fs::perms::owner_all);
}

pid_t wait_for_pid_file(const fs::path& file) {
  if (!wait_until([&] { return fs::exists(file); }, 30s)) return -1;
  return static_cast<pid_t>(std::stol(read_text(file)));
}

// A daemon whose --on-result hook hangs in a child it started (write_hook_with_child).
struct HungHook {
  fs::path hook;
  std::unique_ptr<DaemonProcess> daemon;
  pid_t child = -1;  // the child of the first result's hook
};

// Starts `rig`'s daemon on a simulated device seeded `seed`, its hook under `scratch` with
// --on-result-timeout `timeout_s`; collects 1500 samples and fits them `fits` times; returns once
// the first result's hook has started its child.
void start_hung_hook(HungHook& rig, const fs::path& scratch, const fs::path& config, int seed,
                     const std::string& timeout_s, int fits) {
  rig.hook = scratch / "hang.sh";
  const fs::path child = scratch / "child.pid";
  write_hook_with_child(rig.hook, child);
  rig.daemon = rig_daemon("sim:rate=500,seed=" + std::to_string(seed), config, {},
                          {"--on-result", rig.hook.string(), "--on-result-timeout", timeout_s});
  collect(*rig.daemon, 1500);
  for (int i = 0; i < fits; ++i) ASSERT_EQ(rig.daemon->post("/fit").status, 200);
  rig.child = wait_for_pid_file(child);
  ASSERT_GT(rig.child, 0) << rig.daemon->log_text();
}
}  // namespace

TEST_F(Rig, AStopKillsAHungHookAndItsChildrenAndNamesEachResultLeftUnsentWhichIsNotRetried) {
  HungHook rig;
  ASSERT_NO_FATAL_FAILURE(start_hung_hook(rig, dir_.path(), config(), 37, "600", 3));
  DaemonProcess& daemon = *rig.daemon;
  const fs::path& hook = rig.hook;
  const pid_t sleeper = rig.child;
  daemon.send_signal(SIGTERM);
  // Far less than the hook's 600 s timeout: the stop does not wait for the hook.
  const auto status = daemon.wait_exit(60s);
  ASSERT_TRUE(status.has_value()) << daemon.log_text();
  EXPECT_EQ(WEXITSTATUS(*status), 0);
  EXPECT_TRUE(wait_until([&] { return process_gone(sleeper); }, 30s));
  const fs::path dir = daemon.state_dir() / "on-result";
  const std::string log = daemon.log_text();
  EXPECT_NE(
      log.find(hook.string() + " killed by the stop of magcald for " + (dir / "1.json").string()),
      std::string::npos)
      << log;
  for (const char* name : {"2.json", "3.json"})
    EXPECT_NE(log.find((dir / name).string() + " not handed to the hook: magcald stops"),
              std::string::npos)
        << log;
  EXPECT_FALSE(fs::exists(dir / "1.json"));

  // Not retried at the next start: the hook runs one result at a time in order, so the first
  // run after the restart would be for 1.json if the unsent ones were queued again.
  const fs::path seen = dir_.path() / "seen.txt";
  write_text(hook, "#!/bin/sh\necho \"$1\" >> " + seen.string() + "\n");
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  ASSERT_EQ(daemon.post("/fit").status, 200);
  ASSERT_TRUE(
      wait_until([&] { return daemon.log_text().find(" took ") != std::string::npos; }, 30s))
      << daemon.log_text();
  EXPECT_EQ(read_text(seen), (dir / "4.json").string() + "\n");
}

TEST_F(Rig, AHookKilledAtItsTimeoutTakesTheProcessesItStartedWithIt) {
  HungHook rig;
  ASSERT_NO_FATAL_FAILURE(start_hung_hook(rig, dir_.path(), config(), 38, "1", 1));
  DaemonProcess& daemon = *rig.daemon;
  const pid_t sleeper = rig.child;
  ASSERT_TRUE(wait_until(
      [&] { return metric_value(daemon, "magcal_result_hook_timeouts_total") == 1; }, 30s))
      << daemon.log_text();
  EXPECT_TRUE(wait_until([&] { return process_gone(sleeper); }, 30s));
  if (!process_gone(sleeper)) ::kill(sleeper, SIGKILL);
}

TEST_F(Rig, AHooksOutputIsLoggedUpToABoundEachLineNamingTheHookAndTheRestCounted) {
  // 1 MB, far more than a pipe holds: a worker that stopped reading would leave the hook
  // blocked until its timeout, and the run would never be taken.
  const fs::path hook = dir_.path() / "loud.sh";
  write_text(hook,
             "#!/bin/sh\necho 'pushing to the MES' >&2\nhead -c 1000000 /dev/zero | tr '\\0' x\n");
  fs::permissions(hook, fs::perms::owner_all);
  DaemonConfig c;
  c.args = {"--device",        "sim:rate=500,seed=39", "--config",
            config().string(), "--on-result",          hook.string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  collect(daemon, 1500);
  ASSERT_EQ(daemon.post("/fit").status, 200);
  const std::string took = hook.string() + " took ";
  ASSERT_TRUE(wait_until([&] { return daemon.log_text().find(took) != std::string::npos; }, 60s))
      << daemon.log_text().substr(0, 2000);
  const std::string log = daemon.log_text();
  EXPECT_NE(log.find("<6>on_result: " + hook.string() + ": pushing to the MES\n"),
            std::string::npos)
      << log.substr(0, 2000);
  EXPECT_NE(log.find("<6>on_result: " + hook.string() + ": xxxx"), std::string::npos);
  // 19 + 1000000 bytes printed, 4096 of them logged.
  EXPECT_NE(log.find(hook.string() + ": 995923 more bytes of output not logged (only the first "
                                     "4096 are)"),
            std::string::npos)
      << log.substr(0, 2000);
  EXPECT_LT(log.size(), 64u * 1024u);
}

TEST_F(Rig, AHookProgramThatIsMissingOrNotExecutableIsRefusedAtStartUp) {
  const fs::path plain = dir_.path() / "plain.sh";
  write_text(plain, "#!/bin/sh\nexit 0\n");
  fs::permissions(plain, fs::perms(0644));  // no x bit: exec fails even for root
  struct Case {
    std::string program;
    std::string message;
  };
  const std::vector<Case> cases = {
      {(dir_.path() / "no-such-hook").string(), "No such file or directory"},
      {plain.string(), "Permission denied (not executable by uid "},
      {dir_.path().string(), "not a regular file"},
  };
  for (const Case& k : cases) {
    SCOPED_TRACE(k.program);
    DaemonConfig c;
    c.args = {"--device", "sim", "--on-result", k.program + " --station=3"};
    DaemonProcess daemon(c);
    daemon.start();
    const auto status = daemon.wait_exit(30s);
    ASSERT_TRUE(status.has_value()) << daemon.log_text();
    EXPECT_EQ(WEXITSTATUS(*status), 2);
    EXPECT_NE(daemon.log_text().find("cannot run " + k.program + ": " + k.message),
              std::string::npos)
        << daemon.log_text();
  }
}

TEST_F(Rig, AHookOnlyRootMayExecuteIsRefusedToAnUnprivilegedDaemon) {
  if (::geteuid() != 0) GTEST_SKIP() << "needs root to make a file only root may execute";
  // Root may exec a file with any x bit (access(X_OK) says so too); nobody may not run this one.
  const fs::path hook = dir_.path() / "root-only.sh";
  write_text(hook, "#!/bin/sh\nexit 0\n");
  fs::permissions(hook, fs::perms(0700));
  fs::permissions(dir_.path(), fs::perms(0755));
  DaemonConfig c;
  c.command_prefix = kAsNobody;
  c.args = {"--device", "sim", "--on-result", hook.string()};
  DaemonProcess daemon(c);
  daemon.start();
  const auto status = daemon.wait_exit(30s);
  ASSERT_TRUE(status.has_value()) << daemon.log_text();
  EXPECT_EQ(WEXITSTATUS(*status), 2);
  EXPECT_NE(daemon.log_text().find("cannot run " + hook.string() +
                                   ": Permission denied (not executable by uid 65534)"),
            std::string::npos)
      << daemon.log_text();
}

TEST_F(Rig, AReloadNamingAMissingHookIsRefusedAndTheOldHookStays) {
  const fs::path hook = dir_.path() / "hook.sh", seen = dir_.path() / "seen.txt",
                 missing = dir_.path() / "no-such-hook";
  write_text(hook, "#!/bin/sh\necho \"$1\" >> " + seen.string() + "\n");
  fs::permissions(hook, fs::perms::owner_all);
  write_text(config(), std::string("on-result = ") + hook.string() + "\n" + kRigLimits);
  auto daemon = rig_daemon("sim:rate=500,seed=40", config());
  write_text(config(), std::string("on-result = ") + missing.string() + "\n" + kRigLimits);
  daemon->send_signal(SIGHUP);
  ASSERT_TRUE(wait_until(
      [&] { return daemon->log_text().find("reload refused") != std::string::npos; }, 30s))
      << daemon->log_text();
  EXPECT_NE(daemon->log_text().find("reload refused, nothing changed: "), std::string::npos);
  EXPECT_NE(
      daemon->log_text().find("cannot run " + missing.string() + ": No such file or directory"),
      std::string::npos)
      << daemon->log_text();
  collect(*daemon, 1500);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  ASSERT_TRUE(
      wait_until([&] { return daemon->log_text().find(" took ") != std::string::npos; }, 30s))
      << daemon->log_text();
  EXPECT_EQ(read_text(seen), (daemon->state_dir() / "on-result" / "1.json").string() + "\n");
}

// Only the run's own ends (its coverage target, its --timeout) complete a rotation: a session
// another client stopped is not fitted, exits 1 and, with --until-pass, is turned again; no
// export is written, and an earlier file at --output is left as it was.
TEST_F(Rig, MagcalRunDoesNotPassARotationAnotherClientStoppedAndTurnsTheUnitAgain) {
  auto daemon = rig_daemon("sim:rate=100,seed=41", config());
  const fs::path exported = dir_.path() / "unit.param";
  write_text(exported, "an earlier unit's\n");
  const pid_t pid = spawn(
      rig_run(*daemon, {"--until-coverage", "1", "--timeout", "600", "--until-pass", "--attempts",
                        "2", "--export", "ardupilot", "--output", exported.string()}),
      dir_.path());
  std::vector<std::string> seen;
  for (int attempt = 0; attempt < 2; ++attempt) {
    ASSERT_FALSE(wait_for_new_session(*daemon, seen).empty()) << daemon->log_text();
    EXPECT_EQ(daemon->post("/stop").status, 200);  // another client's stop
  }
  const RunResult r = finish(pid, dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("stop_reason requested"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("attempt 1 of 2 did not pass"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("not written"), std::string::npos) << r.err;
  const json reply = json::parse(r.out);
  EXPECT_EQ(reply["error"]["code"], "ROTATION_NOT_COMPLETED");
  EXPECT_EQ(reply["session"]["id"], seen.back());
  EXPECT_EQ(daemon->get("/result").status, 404);  // neither session was fitted
  EXPECT_EQ(read_text(exported), "an earlier unit's\n");
}

// A fit another client makes during the verification rotation (the page's Fit button) is not
// the calibration the run verifies: that would check the second rotation against itself. The
// test is the bridge, and no rotation ends at a timeout: each lasts until the test has sent it
// enough samples to reach the coverage target, so the other client's fit is made during the
// second rotation whatever the machine's load, and the test checks that it was.
TEST_F(Rig, MagcalRunVerifiesItsOwnFitNotOneAnotherClientMadeMeanwhile) {
  Bridge bridge(43);  // both rotations
  BridgedRun rig;
  ASSERT_NO_FATAL_FAILURE(start_bridged_verify_run(rig, bridge, config(), dir_.path()));
  const auto& daemon = rig.daemon;
  const std::vector<std::string>& seen = rig.seen;
  // Enough of the second rotation for a fit (a live fit needs 50 samples), far from its target.
  constexpr std::uint64_t kPartial = 100;
  bridge.send(rig.pty, static_cast<int>(kPartial));
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) >= kPartial; }, 30s))
      << daemon->status()["session"].dump();
  const auto other = daemon->post("/fit");  // of the collecting second rotation
  ASSERT_EQ(other.status, 200) << other.body;
  ASSERT_EQ(other.json()["session_id"], seen.back());
  // Still collecting after that fit's reply: the fit was made during the second rotation.
  const json during = daemon->status().value("session", json());
  ASSERT_TRUE(during.is_object());
  ASSERT_EQ(during.value("id", ""), seen.back());
  ASSERT_EQ(during.value("state", ""), "collecting") << during.dump();
  ASSERT_TRUE(turn_until_stopped(*daemon, bridge, rig.pty, seen.back()))
      << daemon->status()["session"].dump();
  const RunResult r = finish(rig.pid, dir_.path());
  const json reply = json::parse(r.out);
  EXPECT_EQ(reply["calibration_source"]["session_id"], seen.front()) << r.out;
  EXPECT_EQ(reply["session_id"], seen.back()) << r.out;
  // The other client's fit is the session's latest result: "latest" would have named it.
  EXPECT_EQ(daemon->get("/result").json().value("session_id", ""), seen.back());
}

namespace {

// A listener on 127.0.0.1:`port`, as any other process may open on a port a daemon has just
// left; it never accepts, and closing it resets the connections waiting in its queue.
class PortTaker {
 public:
  explicit PortTaker(int port) : fd_(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0)) {
    const int on = 1;
    ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &on, sizeof on);  // past TIME_WAIT, as magcald
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<std::uint16_t>(port));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    taken_ = ::bind(fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0 &&
             ::listen(fd_, 8) == 0;
  }
  ~PortTaker() { release(); }
  PortTaker(const PortTaker&) = delete;
  PortTaker& operator=(const PortTaker&) = delete;
  bool taken() const { return taken_; }
  void release() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_;
  bool taken_ = false;
};

// Starts `daemon`, whose config listens on a fixed port, until it is healthy. Until a daemon
// binds the port its predecessor left, any process may hold it (a listener, or an outgoing
// connection given it as its ephemeral port), so a start refused with "cannot listen on" is
// made again while `timeout` lasts, and `after_refused` runs after each such refusal; any
// other end of a start ends the waiting at once. Returns the starts made, 0 when none came up.
int start_on_fixed_port(DaemonProcess& daemon, std::chrono::milliseconds timeout,
                        const std::function<void()>& after_refused = {}) {
  int starts = 0;
  bool healthy = false;
  wait_until(
      [&] {
        ++starts;
        daemon.start();
        healthy = daemon.wait_healthy();
        if (healthy || daemon.running()) return true;
        if (daemon.log_text().find("cannot listen on") == std::string::npos) return true;
        if (after_refused) after_refused();
        return false;
      },
      timeout);
  return healthy ? starts : 0;
}

}  // namespace

// A daemon restarted mid-rotation comes back with the session stopped (daemon_restart): the run
// waits for it through the gap and does not fit what reached the disk. The run knows the daemon
// by its URL only, so the successor must listen on the same port; the test takes that port
// itself in the gap, as another process could, and the successor waits for it to be free.
TEST_F(Rig, MagcalRunDoesNotPassARotationCutByADaemonRestart) {
  const fs::path state = dir_.path() / "state";
  fs::create_directories(state);
  auto daemon = rig_daemon("sim:rate=100,seed=42", config(), state);
  const int port = daemon->port();
  const fs::path exported = dir_.path() / "unit.param";
  const pid_t pid =
      spawn(rig_run(*daemon, {"--until-coverage", "1", "--timeout", "600", "--quiet", "--export",
                              "ardupilot", "--output", exported.string()}),
            dir_.path());
  ASSERT_TRUE(wait_until([&] { return daemon->status().value("state", "") == "collecting"; }, 30s));
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(30s).has_value());
  PortTaker other(port);
  DaemonConfig c;
  c.args = {"--device", "sim:rate=100,seed=42",
            "--config", config().string(),
            "--listen", "127.0.0.1:" + std::to_string(port)};
  c.state_dir = state;
  c.add_listen = false;
  DaemonProcess restarted(c);
  const int starts = start_on_fixed_port(restarted, 30s, [&] { other.release(); });
  ASSERT_GT(starts, 0) << restarted.log_text();
  // While the test held the port the first start was refused: the retry brought the daemon up.
  if (other.taken()) {
    EXPECT_GE(starts, 2) << restarted.log_text();
  }
  const RunResult r = finish(pid, dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("stop_reason daemon_restart"), std::string::npos) << r.err;
  EXPECT_EQ(json::parse(r.out)["session"]["stop_reason"], "daemon_restart");
  EXPECT_EQ(restarted.get("/result").status, 404);
  EXPECT_FALSE(fs::exists(exported));
}

// The export is written on a pass only: a failing unit leaves an earlier file untouched, also
// after --until-pass's last attempt; a pass writes the file whole and leaves no temporary.
TEST_F(Rig, MagcalRunWritesTheExportOnlyForAPassAndWithTheExportOptions) {
  auto daemon = rig_daemon("sim:rate=500,seed=43", config());
  const fs::path exported = dir_.path() / "unit.param";
  write_text(exported, "an earlier unit's\n");
  const auto failed =
      run(rig_run(*daemon,
                  {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--until-pass",
                   "--attempts", "2", "--fit-body", R"({"acceptance": {"radius_std_max": 0.0001}})",
                   "--export", "ardupilot", "--output", exported.string()}),
          dir_.path());
  EXPECT_EQ(failed.exit_code, 3) << failed.err;
  EXPECT_NE(failed.err.find("radius_std_max"), std::string::npos) << failed.err;
  EXPECT_NE(failed.err.find("not written (the unit did not pass); the file there is an earlier"),
            std::string::npos)
      << failed.err;
  EXPECT_EQ(read_text(exported), "an earlier unit's\n");

  const auto passed =
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--verify",
                            "--export", "ardupilot", "--external", "--orient", "4", "--driver",
                            "qmc5883l", "--output", exported.string()}),
          dir_.path());
  ASSERT_EQ(passed.exit_code, 0) << passed.err;
  const std::string text = read_text(exported);
  EXPECT_NE(text.find("\nCOMPASS_EXTERNAL,1\n"), std::string::npos) << text;
  EXPECT_NE(text.find("\nCOMPASS_ORIENT,4\n"), std::string::npos) << text;
  EXPECT_NE(text.find("qmc5883l driver"), std::string::npos) << text;
  for (const auto& entry : fs::directory_iterator(dir_.path()))
    EXPECT_EQ(entry.path().filename().string().find(".tmp-"), std::string::npos) << entry.path();

  const auto bad = run(
      rig_run(*daemon, {"--export", "ardupilot", "--orient", "44", "--output", exported.string()}),
      dir_.path());
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("44"), std::string::npos) << bad.err;

  // The c export takes no frame options: refused before a rotation, not by the daemon's 400
  // after one; without them the run's query is one the daemon takes (format=c alone).
  const std::size_t sessions = daemon->get("/sessions").json()["sessions"].size();
  const auto meaningless = run(
      rig_run(*daemon, {"--export", "c", "--driver", "qmc5883l", "--output", exported.string()}),
      dir_.path());
  EXPECT_EQ(meaningless.exit_code, 2);
  EXPECT_NE(meaningless.err.find("--driver applies only to the ardupilot, px4 exports, not to c"),
            std::string::npos)
      << meaningless.err;
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), sessions);
  const fs::path header = dir_.path() / "unit.h";
  const auto c_export =
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--export",
                            "c", "--output", header.string()}),
          dir_.path());
  ASSERT_EQ(c_export.exit_code, 0) << c_export.err;
  EXPECT_NE(read_text(header).find("mag_b"), std::string::npos) << read_text(header);
}

// An export the target refuses (a result in counts for ArduPilot) is exit 1, as `magcal fit
// --format ardupilot`, with the daemon's code on stderr and the fit on stdout; --output is not
// written for that reason, which stderr says, not that the run failed.
TEST_F(Rig, MagcalRunSaysWhyTheDaemonRefusedTheExport) {
  DaemonConfig c;
  c.args = {"--device", "sim:rate=500,seed=44", "--units", "counts", "--config", config().string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const fs::path exported = dir_.path() / "unit.param";
  const auto r = run(rig_run(daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet",
                                      "--export", "ardupilot", "--output", exported.string()}),
                     dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("export refused (UNITS_NOT_PHYSICAL: "), std::string::npos) << r.err;
  // The daemon's advice, which is this user's too: magcald's option, not `magcal fit`'s.
  EXPECT_NE(r.err.find("record a new session under magcald's `--units uT`"), std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("magcal fit --units"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(exported.string() + " not written (the export was refused)"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(json::parse(r.out)["units"], "counts");
  EXPECT_FALSE(fs::exists(exported));
}

// --until-pass does not turn a unit again for a refusal of the setup: a result in counts is
// refused for ArduPilot on every rotation, so the run ends after the first with exit 1.
TEST_F(Rig, UntilPassEndsAtOnceOnAnExportRefusalNoRotationCanChange) {
  DaemonConfig c;
  c.args = {"--device", "sim:rate=500,seed=46", "--units", "counts", "--config", config().string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const fs::path exported = dir_.path() / "unit.param";
  const auto r = run(
      rig_run(daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--until-pass",
                       "--attempts", "3", "--export", "ardupilot", "--output", exported.string()}),
      dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("export refused (UNITS_NOT_PHYSICAL: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("attempt 1 of 3: the export refusal UNITS_NOT_PHYSICAL does not depend "
                       "on the samples"),
            std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("turn the unit again"), std::string::npos) << r.err;
  EXPECT_EQ(daemon.get("/sessions").json()["sessions"].size(), 1u);  // one rotation, not three
  EXPECT_EQ(json::parse(r.out)["units"], "counts");
  EXPECT_FALSE(fs::exists(exported));
}

// A fit refusal of the setup ends --until-pass after one rotation, as an export one does: a
// prior fitted in another unit (PRIOR_UNITS) refuses every rotation alike, exit 1 with the
// reason; a prior that does not exist is the daemon's 404, an error, exit 2. A refusal of the
// samples (too few of them: the timeout stops a slow bridge's rotation at a few) is turned again.
TEST_F(Rig, UntilPassEndsAtOnceOnAFitRefusalOfTheSetupAndRetriesOneOfTheSamples) {
  const std::string help = words_of(run({MAGCAL_PATH, "run", "--help"}, dir_.path()).out);
  EXPECT_NE(help.find("ends the run at once, exit 1: INVALID_OPTION, BAD_PRIOR, PRIOR_UNITS, "
                      "PRIOR_GAIN, UNITS_MISMATCH, GAIN_MISMATCH, BAD_CALIBRATION, "
                      "UNITS_NOT_PHYSICAL."),
            std::string::npos)
      << help;
  auto daemon = rig_daemon("sim:rate=500,seed=60", config());
  ASSERT_EQ(
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet"}), dir_.path())
          .exit_code,
      0);
  const auto units = run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet",
                                           "--until-pass", "--attempts", "3", "--fit-body",
                                           R"({"prior": "latest", "units": "gauss"})"}),
                         dir_.path());
  EXPECT_EQ(units.exit_code, 1) << units.err;
  EXPECT_NE(units.err.find("cannot calibrate: PRIOR_UNITS: "), std::string::npos) << units.err;
  EXPECT_NE(units.err.find("attempt 1 of 3: the fit refusal PRIOR_UNITS does not depend on the "
                           "samples"),
            std::string::npos)
      << units.err;
  EXPECT_EQ(units.err.find("turn the unit again"), std::string::npos) << units.err;
  EXPECT_EQ(json::parse(units.out)["error"]["code"], "PRIOR_UNITS");
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), 2u);  // one rotation, not three

  const auto missing =
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--until-pass",
                            "--attempts", "3", "--fit-body", R"({"prior": "no-such-session"})"}),
          dir_.path());
  EXPECT_EQ(missing.exit_code, 2) << missing.err;
  EXPECT_NE(missing.err.find("NO_RESULT"), std::string::npos) << missing.err;
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), 3u);

  // 15 Hz for 0.2 s: a handful of samples, fewer than the 10 the smallest model needs.
  auto slow = rig_daemon("sim:rate=15,seed=61", config());
  const auto few =
      run(rig_run(*slow, {"--timeout", "0.2", "--until-pass", "--attempts", "2"}), dir_.path());
  EXPECT_EQ(few.exit_code, 1) << few.err;
  EXPECT_NE(few.err.find("TOO_FEW_SAMPLES"), std::string::npos) << few.err;
  EXPECT_NE(few.err.find("attempt 1 of 2 did not pass; turn the unit again"), std::string::npos)
      << few.err;
  EXPECT_EQ(slow->get("/sessions").json()["sessions"].size(), 2u);
}

// A verification rotation whose field is a third of the calibration's (what samples in another
// unit give) is a field mismatch, and `magcal run --verify` fails it, exit 3 with the reason,
// even with no acceptance limits anywhere, where the fit's good verdict alone would pass. The
// test is the bridge: the first rotation is the default unit, the second the weak field.
TEST_F(Rig, MagcalRunVerifyFailsAFieldMismatchEvenWithoutLimits) {
  write_text(config(), "");
  Bridge unit(62);
  magcal::sim::SimOptions weak_options;
  weak_options.seed = 63;
  weak_options.format = magcal::protocol::Format::binary;
  weak_options.truth.field_ut = 16;
  Bridge weak(weak_options);
  BridgedRun rig;
  ASSERT_NO_FATAL_FAILURE(start_bridged_verify_run(rig, unit, config(), dir_.path()));
  const auto& daemon = rig.daemon;
  const std::vector<std::string>& seen = rig.seen;
  ASSERT_TRUE(turn_until_stopped(*daemon, weak, rig.pty, seen.back()))
      << daemon->status()["session"].dump();
  const RunResult r = finish(rig.pid, dir_.path());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("acceptance failed: field_mismatch"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("another unit"), std::string::npos) << r.err;
  const json reply = json::parse(r.out);
  ASSERT_TRUE(reply.contains("field_mismatch")) << r.out;
  EXPECT_LT(reply["field_mismatch"]["ratio"].get<double>(), 0.5) << r.out;
  // The fit itself was good: only the verification failed.
  const json fit = daemon->get("/sessions/" + seen.front() + "/result").json();
  EXPECT_NE(fit["quality"]["verdict"], "poor") << fit.dump(2);
}

// The client reads a token file by magcald's rules: a Windows line end is trimmed, a file group
// or others may write is refused, so is one with a byte-order mark. Run as an unprivileged user:
// root would read any file.
TEST_F(Rig, MagcalRunReadsTheTokenFileAsMagcaldDoes) {
  const fs::path shared = dir_.path() / "nobody";
  fs::create_directory(shared);
  fs::permissions(dir_.path(), fs::perms(0755));
  fs::permissions(shared, fs::perms(0755));
  const auto token_file = [&](const std::string& name, mode_t mode,
                              const std::string& text = "s3cr3t-token\r\n") {
    const fs::path path = shared / name;
    write_text(path, text);
    EXPECT_EQ(::chown(path.c_str(), kNobody, kNobody), 0);
    EXPECT_EQ(::chmod(path.c_str(), mode), 0);
    return path;
  };
  const fs::path good = token_file("token", 0600), writable = token_file("token-620", 0620);
  const fs::path marked = token_file("token-bom", 0600, "\xEF\xBB\xBFs3cr3t-token\r\n");
  DaemonConfig c;
  c.args = {"--device",        "sim:rate=500,seed=45", "--config",
            config().string(), "--token-file",         good.string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  daemon.set_token("s3cr3t-token");
  const auto as_nobody = [&](const fs::path& token) {
    std::vector<std::string> args = kAsNobody;
    const std::vector<std::string> rest = rig_run(
        daemon,
        {"--token-file", token.string(), "--until-coverage", "0.8", "--timeout", "60", "--quiet"});
    args.insert(args.end(), rest.begin(), rest.end());
    return run(args, dir_.path());
  };
  const auto accepted = as_nobody(good);
  EXPECT_EQ(accepted.exit_code, 0) << accepted.err;
  const auto refused = as_nobody(writable);
  EXPECT_EQ(refused.exit_code, 2) << refused.err;
  EXPECT_NE(refused.err.find("writable by group or others (mode 0620)"), std::string::npos)
      << refused.err;
  const auto bom = as_nobody(marked);
  EXPECT_EQ(bom.exit_code, 2) << bom.err;
  EXPECT_NE(bom.err.find("token file " + marked.string() + " starts with a UTF-8 byte-order mark"),
            std::string::npos)
      << bom.err;
  EXPECT_NE(bom.err.find("save the file without it"), std::string::npos) << bom.err;
  EXPECT_EQ(daemon.get("/sessions").json()["sessions"].size(), 1u);  // the refused one sent none
}

// Without --driver the export is in the frame of the daemon's chip, as --help says: a
// qmc5883l daemon's px4 export names the qmc5883l driver's axes.
TEST_F(Rig, MagcalRunExportsInTheDaemonsChipsFrameAsItsHelpSays) {
  const auto help = run({MAGCAL_PATH, "run", "--help"}, dir_.path());
  ASSERT_EQ(help.exit_code, 0);
  EXPECT_NE(words_of(help.out).find("(default: the daemon's chip, else hmc5883l)"),
            std::string::npos)
      << help.out;
  DaemonConfig c;
  c.args = {"--device", "sim:rate=500,seed=45", "--chip", "qmc5883l",
            "--config", config().string()};
  DaemonProcess daemon(c);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy()) << daemon.log_text();
  const fs::path exported = dir_.path() / "unit.px4";
  const auto r = run(rig_run(daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet",
                                      "--export", "px4", "--output", exported.string()}),
                     dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(read_text(exported).find("# Frame: the qmc5883l driver's"), std::string::npos)
      << read_text(exported);
}

namespace {
// The numbers after each `marker` in `text`, in order.
std::vector<double> numbers_after(const std::string& text, const std::string& marker) {
  std::vector<double> found;
  for (std::size_t at = text.find(marker); at != std::string::npos; at = text.find(marker, at + 1))
    found.push_back(std::stod(text.substr(at + marker.size())));
  return found;
}
}  // namespace

// A rotation the timeout cuts short says the coverage that judges it — its fit's, the value the
// coverage_min check names — at every attempt, also one cut before the first live fit (1.5 s
// at 160 Hz), when the session still showed its raw estimate.
TEST_F(Rig, MagcalRunSaysTheCoverageTheTimeoutStoppedAtAsTheFitSeesIt) {
  auto daemon = rig_daemon("sim:rate=160,seed=23", config());
  const auto r =
      run(rig_run(*daemon, {"--timeout", "1.5", "--until-pass", "--attempts", "2", "--quiet",
                            "--fit-body", R"({"acceptance": {"coverage_min": 0.99}})"}),
          dir_.path());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  const std::vector<double> said = numbers_after(r.err, "; the fit's coverage ");
  const std::vector<double> judged = numbers_after(r.err, "coverage_min (value ");
  ASSERT_EQ(said.size(), 2u) << r.err;
  ASSERT_EQ(judged.size(), 2u) << r.err;
  for (std::size_t n = 0; n < said.size(); ++n)
    EXPECT_NEAR(said[n], judged[n], 0.005) << "attempt " << n + 1 << ":\n" << r.err;
  EXPECT_EQ(r.err.find("the session's coverage"), std::string::npos) << r.err;
  // The last attempt's: its result, and its session in the history, which takes the result's.
  const json result = json::parse(r.out);
  const double fraction = result["coverage"]["fraction"].get<double>();
  EXPECT_NEAR(said.back(), fraction, 0.005) << r.err;
  const json newest = daemon->get("/sessions").json()["sessions"][0];
  EXPECT_EQ(newest["coverage"]["fraction"].get<double>(), fraction);
  EXPECT_EQ(newest["coverage"]["source"], "result");
}

// The bridge unplugged mid-rotation: the run says so while it waits, in device.error's words,
// says when it is back, and the summary says how long the rotation went without it.
TEST_F(Rig, MagcalRunSaysAnUnpluggedDeviceAtOnceWaitsForItAndSaysHowLongItWasGone) {
  LinkedTty tty("magcal-rig-unplug");  // the udev rule's link, as a replug keeps it
  // No stale in this test: the bridge is silent between the test's writes.
  auto daemon =
      rig_daemon(tty.path().string(), config(), {},
                 {"--format", "binary", "--reconnect-max", "0.2", "--stale-after", "600"});
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  const pid_t pid = spawn(
      rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "600", "--quiet"}), dir_.path());
  std::vector<std::string> seen;
  ASSERT_FALSE(wait_for_new_session(*daemon, seen).empty()) << daemon->log_text();
  Bridge bridge(61);
  bridge.send(tty.pty(), 100);
  ASSERT_TRUE(
      wait_until([&] { return daemon->status()["session"].value("samples", 0) == 100; }, 30s));
  tty.unplug();
  const fs::path err = dir_.path() / "stderr";
  const std::string gone = "rotation 1: the device is disconnected: ";
  ASSERT_TRUE(wait_until([&] { return read_text(err).find(gone) != std::string::npos; }, 30s))
      << read_text(err);
  // In the daemon's words: the reason it logged.
  const std::string said = read_text(err);
  const std::size_t at = said.find(gone) + gone.size();
  const std::string words = said.substr(at, said.find("; waiting", at) - at);
  EXPECT_FALSE(words.empty()) << said;
  EXPECT_NE(daemon->log_text().find(words), std::string::npos) << said << daemon->log_text();
  EXPECT_NE(said.find("waiting for it until the timeout"), std::string::npos) << said;
  EXPECT_EQ(waitpid(pid, nullptr, WNOHANG), 0) << "the run gave up on the unplug: " << said;

  tty.plug();
  // One frame at a time until the run has seen the device back, then the rest of the rotation.
  ASSERT_TRUE(wait_until(
      [&] {
        if (connected(*daemon)) bridge.send(tty.pty(), 1);
        return read_text(err).find("rotation 1: the device is back after ") != std::string::npos;
      },
      30s))
      << read_text(err);
  ASSERT_TRUE(turn_until_stopped(*daemon, bridge, tty.pty(), seen.back()))
      << daemon->status().dump();
  const RunResult r = finish(pid, dir_.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("rotation 1: the device was gone for "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(" s of this rotation (disconnected: " + words + ")"), std::string::npos)
      << r.err;
  EXPECT_EQ(r.err.find("still was at its end"), std::string::npos) << r.err;
}

// A bridge plugged in but silent (stale): said once, not at every poll as its age grows, and
// its return is said too.
TEST_F(Rig, MagcalRunSaysASilentDeviceOnceAndWhenItSendsAgain) {
  Bridge bridge(62);
  BridgedRun rig;
  ASSERT_NO_FATAL_FAILURE(start_bridged_run_quick_to_stale(rig, bridge, config(), dir_.path()));
  const fs::path err = dir_.path() / "stderr";
  const std::string silent = "rotation 1: the device is silent (no frame for ";
  ASSERT_TRUE(wait_until([&] { return read_text(err).find(silent) != std::string::npos; }, 30s))
      << read_text(err);
  // Stale for a while longer: its age grows, and is not said again.
  ASSERT_TRUE(wait_until(
      [&] {
        const json age = rig.daemon->status()["device"]["last_frame_age_s"];
        return age.is_number() && age.get<double>() > 2.0;
      },
      30s));
  ASSERT_TRUE(wait_until(
      [&] {
        bridge.send(rig.pty, 1);
        return read_text(err).find("rotation 1: the device is back after ") != std::string::npos;
      },
      30s))
      << read_text(err);
  ASSERT_TRUE(turn_until_stopped(*rig.daemon, bridge, rig.pty, rig.seen.back()))
      << rig.daemon->status().dump();
  const RunResult r = finish(rig.pid, dir_.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  std::size_t said = 0;
  for (std::size_t at = r.err.find(silent); at != std::string::npos;
       at = r.err.find(silent, at + 1))
    ++said;
  EXPECT_EQ(said, 1u) << r.err;
  EXPECT_NE(r.err.find(" s of this rotation (silent (no frame for "), std::string::npos) << r.err;
}

// A bridge whose sensor goes away sends heartbeats: not silent, it is said as a bridge without
// its sensor, and the sensor's return as the device's.
TEST_F(Rig, MagcalRunSaysABridgeSendingHeartbeatsHasNoSensor) {
  Bridge bridge(63);
  BridgedRun rig;
  ASSERT_NO_FATAL_FAILURE(start_bridged_run_quick_to_stale(rig, bridge, config(), dir_.path()));
  const fs::path err = dir_.path() / "stderr";
  const std::string said =
      "rotation 1: the device is without its sensor (the bridge sends "
      "heartbeats, no readings: check the sensor's wiring)";
  std::uint16_t next = 0;
  ASSERT_TRUE(wait_until(
      [&] {
        std::vector<std::uint8_t> heartbeat(MAGCAL_FRAME_SIZE);
        magcal_heartbeat_encode(heartbeat.data(), next++);
        rig.pty.write(heartbeat);
        return read_text(err).find(said) != std::string::npos;
      },
      30s))
      << read_text(err);
  ASSERT_TRUE(wait_until(
      [&] {
        bridge.send(rig.pty, 1);
        return read_text(err).find("rotation 1: the device is back after ") != std::string::npos;
      },
      30s))
      << read_text(err);
  ASSERT_TRUE(turn_until_stopped(*rig.daemon, bridge, rig.pty, rig.seen.back()))
      << rig.daemon->status().dump();
  const RunResult r = finish(rig.pid, dir_.path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("silent"), std::string::npos) << r.err;
}

// The options that say how to read a FILE are named as such with --daemon, not as unknown:
// magcald reads its own samples.
TEST_F(Rig, MagcalVerifyWithDaemonSaysTheFileOptionsApplyToFilesOnly) {
  const std::vector<std::vector<std::string>> cases = {
      {"--units", "gauss"}, {"--input-units", "mG"}, {"--columns", "1,2,3"}, {"--skip-bad"}};
  for (const auto& option : cases) {
    SCOPED_TRACE(option[0]);
    std::vector<std::string> args = {MAGCAL_PATH,          "verify",        "--daemon",
                                     "http://127.0.0.1:1", "--calibration", "latest"};
    args.insert(args.end(), option.begin(), option.end());
    const auto r = run(args, dir_.path());
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find(option[0] + " applies to files only, not with --daemon"),
              std::string::npos)
        << r.err;
    EXPECT_EQ(r.err.find("unknown option"), std::string::npos) << r.err;
  }
}

// An --output this user cannot write is a usage error before any session starts, not a
// failure found after a whole rotation and a pass: a directory that is missing, one the user
// may not write (as uid 65534: root writes anywhere), a directory given as the file.
TEST_F(Rig, MagcalRunRefusesAnOutputItCannotWriteBeforeAnySessionStarts) {
  auto daemon = rig_daemon("sim:rate=500,seed=46", config());
  const fs::path missing = dir_.path() / "no-such-dir" / "unit.param";
  const auto r = run(rig_run(*daemon, {"--timeout", "60", "--quiet", "--export", "ardupilot",
                                       "--output", missing.string()}),
                     dir_.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("--output " + missing.string() + ": cannot write in " +
                       missing.parent_path().string() + ": No such file or directory"),
            std::string::npos)
      << r.err;

  const fs::path closed = dir_.path() / "root-only";
  fs::create_directory(closed);
  fs::permissions(dir_.path(), fs::perms(0755));
  fs::permissions(closed, fs::perms(0755));
  std::vector<std::string> args = kAsNobody;
  const std::vector<std::string> rest =
      rig_run(*daemon, {"--timeout", "60", "--quiet", "--export", "px4", "--output",
                        (closed / "unit.px4").string()});
  args.insert(args.end(), rest.begin(), rest.end());
  const auto denied = run(args, dir_.path());
  EXPECT_EQ(denied.exit_code, 2) << denied.err;
  EXPECT_NE(denied.err.find("cannot write in " + closed.string() + ": Permission denied"),
            std::string::npos)
      << denied.err;
  EXPECT_TRUE(fs::is_empty(closed));

  const auto directory = run(rig_run(*daemon, {"--timeout", "60", "--quiet", "--export", "c",
                                               "--output", closed.string()}),
                             dir_.path());
  EXPECT_EQ(directory.exit_code, 2) << directory.err;
  EXPECT_NE(directory.err.find("--output " + closed.string() + " is a directory"),
            std::string::npos)
      << directory.err;
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), 0u);
}

// A passed unit whose export cannot be written at the end (here a directory put where the file
// goes while the unit turns) names its session and the route that still serves the export.
TEST_F(Rig, MagcalRunThatCannotWriteAPassedExportNamesTheRouteThatServesIt) {
  auto daemon = rig_daemon("sim:rate=200,seed=47", config());
  const fs::path exported = dir_.path() / "unit.param";
  const pid_t pid =
      spawn(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--export",
                              "ardupilot", "--external", "--output", exported.string()}),
            dir_.path());
  ASSERT_TRUE(wait_until([&] { return daemon->status().value("state", "") == "collecting"; }, 30s));
  fs::create_directory(exported);
  write_text(exported / "keeps-the-rename-out", "");
  const RunResult r = finish(pid, dir_.path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  const json result = json::parse(r.out);
  const std::string id = result.value("session_id", "");
  ASSERT_FALSE(id.empty()) << r.out;
  EXPECT_TRUE(result["acceptance"]["pass"]) << r.out;
  const std::string route = "/sessions/" + id + "/result?format=ardupilot&external=true&orient=0";
  EXPECT_NE(r.err.find("the unit passed (session " + id + "): its export is GET " + route),
            std::string::npos)
      << r.err;
  const auto served = daemon->get(route);
  EXPECT_EQ(served.status, 200);
  EXPECT_NE(served.body.find("\nCOMPASS_EXTERNAL,1\n"), std::string::npos) << served.body;
}

// Options the daemon would refuse (under its API's names) or the run would ignore are usage
// errors naming the option, before any session starts.
TEST_F(Rig, MagcalRunRefusesOptionsItWouldIgnoreOrTheDaemonRefuseBeforeAnySession) {
  auto daemon = rig_daemon("sim:rate=500,seed=48", config());
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"--attempts", "3"}, "--attempts applies only with --until-pass"},
      {{"--until-coverage", "0"}, "--until-coverage '0' is not a fraction in (0, 1]"},
      {{"--until-coverage", "1.5"}, "--until-coverage '1.5' is not a fraction in (0, 1]"},
      {{"--label", std::string(201, 'x')},
       "is not a string of at most 200 bytes of well-formed UTF-8"},
      {{"--label", "unit\xff"}, "is not a string of at most 200 bytes of well-formed UTF-8"},
      {{"--fit-body", R"({"acceptance": {"coverage_min": 2}})"},
       "has a bad limit: acceptance coverage_min: 2 is not a number from 0 to 1"},
      {{"--timeout", "0"}, "--timeout '0' must be a number in (0, 604800]"},
      {{"--fit-body", R"({"model":"full","model":"offset"})"},
       "gives the key 'model' twice in one object"},
      // What POST /fit would refuse after the rotation, read by the daemon's own parse.
      {{"--fit-body", R"({"model":"bogus"})"},
       "is refused by POST /fit: model must be one of auto, offset, diagonal, full"},
      {{"--fit-body", R"({"modle":"full"})"}, "is refused by POST /fit: unknown field 'modle'"},
      {{"--fit-body", R"({"form":"lower"})"},
       "is refused by POST /fit: form must be one of symmetric, upper"},
      {{"--fit-body", R"({"field":0})"},
       "is refused by POST /fit: field must be a number from 0.001 to 1000000"},
      {{"--fit-body", R"({"units":"furlongs"})"}, "is refused by POST /fit: units must be one of"},
      {{"--fit-body", R"({"prior":3})"}, "is refused by POST /fit: prior must be a session id"},
      {{"--fit-body", R"({"prior":"latest","form":"upper"})"},
       "is refused by POST /fit: form does not apply with a prior"},
  };
  for (const auto& [options, said] : cases) {
    std::vector<std::string> extra = options;
    extra.insert(extra.end(), {"--timeout", "60", "--quiet"});
    if (options[0] == "--timeout") extra.resize(options.size());
    const auto r = run(rig_run(*daemon, extra), dir_.path());
    EXPECT_EQ(r.exit_code, 2) << options[0] << ": " << r.err;
    EXPECT_NE(r.err.find(said), std::string::npos) << r.err;
  }
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), 0u);
  // The label the daemon takes, at its limit, is taken.
  const auto longest = run(rig_run(*daemon, {"--label", std::string(200, 'x'), "--until-coverage",
                                             "0.8", "--timeout", "60", "--quiet"}),
                           dir_.path());
  EXPECT_EQ(longest.exit_code, 0) << longest.err;
}

// A verification has no verdict: a verdicts limit asked of one is refused (magcal verify's
// list, POST /verify's body, magcal verify --daemon), not passed with no check; the configured
// verdicts keep judging fits, and magcal run --verify judges them on its fit. An --accept
// that sets no limit is refused rather than passing every unit with no check.
TEST_F(Rig, AVerdictsLimitOnAVerificationIsRefusedNotPassedWithNoCheck) {
  auto daemon = rig_daemon("sim:rate=500,seed=49", config());
  const std::string url = "http://127.0.0.1:" + std::to_string(daemon->port());
  collect(*daemon, 3000);
  const auto fitted = daemon->post("/fit", "{}");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json fit_checks = fitted.json()["acceptance"]["checks"];
  EXPECT_TRUE(std::any_of(fit_checks.begin(), fit_checks.end(), [](const json& c) {
    return c["name"] == "verdicts";
  })) << fitted.body;
  const fs::path result = dir_.path() / "result.json";
  write_text(result, fitted.body);
  const std::string samples = (daemon->state_dir() / "sessions" /
                               fitted.json()["session_id"].get<std::string>() / "samples.csv")
                                  .string();
  const std::string said = "acceptance verdicts applies to fits only";

  const auto file = run({MAGCAL_PATH, "verify", "--calibration", result.string(), "--accept",
                         "verdicts=poor", samples},
                        dir_.path());
  EXPECT_EQ(file.exit_code, 2) << file.err;
  EXPECT_NE(file.err.find(said), std::string::npos) << file.err;
  const auto body = daemon->post("/verify", R"({"calibration": "latest",
                                                 "acceptance": {"verdicts": ["poor"]}})");
  EXPECT_EQ(body.status, 400);
  EXPECT_NE(body.body.find(said), std::string::npos) << body.body;
  const auto remote = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", "latest",
                           "--accept", "verdicts=poor"},
                          dir_.path());
  EXPECT_EQ(remote.exit_code, 2) << remote.err;
  EXPECT_NE(remote.err.find(said), std::string::npos) << remote.err;
  // The config's verdicts judge the fit, not the verification: no verdicts check there.
  const auto configured = daemon->post("/verify", R"({"calibration": "latest"})");
  ASSERT_EQ(configured.status, 200) << configured.body;
  const json verified = configured.json();  // named: a range-for over a temporary's member dangles
  for (const json& c : verified["acceptance"]["checks"]) EXPECT_NE(c["name"], "verdicts");

  const fs::path empty = dir_.path() / "empty.conf";
  write_text(empty, "[acceptance]\n");
  for (const char* command : {"fit", "verify"}) {
    std::vector<std::string> args = {MAGCAL_PATH, command, "--accept", empty.string(), samples};
    if (std::string(command) == "verify")
      args.insert(args.begin() + 2, {"--calibration", result.string()});
    const auto none = run(args, dir_.path());
    EXPECT_EQ(none.exit_code, 2) << command << ": " << none.err;
    EXPECT_NE(none.err.find("sets no limit"), std::string::npos) << none.err;
  }

  // magcal run --verify: a fit whose verdict the limit refuses fails before a second rotation.
  const std::size_t sessions = daemon->get("/sessions").json()["sessions"].size();
  const auto refused =
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--verify",
                            "--fit-body", R"({"acceptance": {"verdicts": ["poor"]}})"}),
          dir_.path());
  EXPECT_EQ(refused.exit_code, 3) << refused.err;
  EXPECT_NE(refused.err.find("acceptance failed: verdicts"), std::string::npos) << refused.err;
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"].size(), sessions + 1);
  const auto passed =
      run(rig_run(*daemon, {"--until-coverage", "0.8", "--timeout", "60", "--quiet", "--verify",
                            "--fit-body", R"({"acceptance": {"verdicts": ["good", "marginal"]}})"}),
          dir_.path());
  EXPECT_EQ(passed.exit_code, 0) << passed.err;
  EXPECT_EQ(json::parse(passed.out)["kind"], "verification");
}
