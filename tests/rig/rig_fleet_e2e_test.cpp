// A fleet of rigs end to end, through the real magcald (its built-in simulated bridge, or a pty)
// and the real `magcal`: a collector polling GET /results, verifying a named session (also one
// only on disk, after a restart), the bridge, chip and session in the session object and in
// every export, the prior of POST /fit, and `magcal run --until-pass`.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "daemon_harness.hpp"
#include "process_run.hpp"
#include "rig_limits.hpp"
#include "text_files.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

// Another unit for the simulator: its default soft iron with the hard iron 12.3 uT (a quarter of
// the 48 uT field) off on x.
constexpr const char* kOtherUnit = R"({"hard_iron_ut": [-0.7, -43.1, -7.9]})";

class Fleet : public ::testing::Test {
 protected:
  void SetUp() override { write_text(config(), kRigLimits); }
  fs::path config() const { return dir_.path() / "magcald.conf"; }
  fs::path state() const { return dir_.path() / "state"; }

  // A daemon on `device` over the test's state dir (kept across restarts), or over a fresh one,
  // with `extra` arguments.
  std::unique_ptr<DaemonProcess> daemon(const std::string& device, bool own_state = false,
                                        const std::vector<std::string>& extra = {}) {
    DaemonConfig c;
    c.args = {"--device", device, "--config", config().string()};
    c.args.insert(c.args.end(), extra.begin(), extra.end());
    if (!own_state) {
      fs::create_directories(state());
      c.state_dir = state();
    }
    auto d = std::make_unique<DaemonProcess>(c);
    d->start();
    EXPECT_TRUE(d->wait_healthy()) << d->log_text();
    return d;
  }

  // A session of `samples` samples (with `label`), waited for until it has stopped by itself.
  static std::string collect(DaemonProcess& d, int samples, const std::string& label = "") {
    json body = {{"max_samples", samples}};
    if (!label.empty()) body["label"] = label;
    const auto started = d.post("/start", body.dump());
    EXPECT_EQ(started.status, 201) << started.body;
    EXPECT_TRUE(wait_until([&] { return d.status().value("state", "") == "stopped"; }, 90s))
        << d.log_text();
    return started.json().value("id", std::string());
  }

  std::vector<std::string> run_args(const DaemonProcess& d, std::vector<std::string> extra) const {
    std::vector<std::string> args = {MAGCAL_PATH, "run", "--daemon",
                                     "http://127.0.0.1:" + std::to_string(d.port())};
    args.insert(args.end(), extra.begin(), extra.end());
    return args;
  }

  TempDir dir_{"magcal-fleet"};
};

bool has_issue(const json& result, const std::string& code) {
  for (const json& issue : result["quality"]["issues"])
    if (issue["code"] == code) return true;
  return false;
}

}  // namespace

TEST_F(Fleet, ACollectorPollingResultsSinceSeesEachResultOnceAcrossARestart) {
  std::string first, second;
  {
    auto d = daemon("sim:rate=500,seed=41");
    const json empty = d->get("/results").json();
    EXPECT_EQ(empty["results"], json::array());
    EXPECT_EQ(empty["next_since"], 0);
    first = collect(*d, 1500, "unit A");
    ASSERT_EQ(d->post("/fit").status, 200);
    const json one = d->get("/results?since=0").json();
    ASSERT_EQ(one["results"].size(), 1u) << one.dump(2);
    const json& entry = one["results"][0];
    EXPECT_EQ(entry["kind"], "fit");
    EXPECT_EQ(entry["session_id"], first);
    EXPECT_EQ(entry["result_seq"], 1);
    EXPECT_TRUE(entry["acceptance_pass"]) << entry.dump(2);
    EXPECT_TRUE(entry["verdict"].is_string());
    EXPECT_EQ(entry["result"]["session_id"], first);
    EXPECT_EQ(entry["result"]["label"], "unit A");
    EXPECT_EQ(one["next_since"], 1);
    EXPECT_FALSE(one["more"]);
    // Nothing new since then.
    EXPECT_EQ(d->get("/results?since=1").json()["results"], json::array());
    second = collect(*d, 1500, "unit B");
    ASSERT_EQ(d->post("/fit").status, 200);
    const json two = d->get("/results?since=1").json();
    ASSERT_EQ(two["results"].size(), 1u);
    EXPECT_EQ(two["results"][0]["session_id"], second);
    EXPECT_EQ(two["next_since"], 2);
    // By time: everything after a past time, nothing after a future one.
    EXPECT_EQ(d->get("/results?since=2000-01-01T00:00:00Z").json()["results"].size(), 2u);
    EXPECT_EQ(d->get("/results?since=2999-01-01T00:00:00Z").json()["results"], json::array());
    EXPECT_EQ(d->get("/results?since=2024-02-29T23:59:59Z").json()["results"].size(), 2u);
    // A since that is neither is a 400 with the usual envelope.
    // A time that does not exist is no time either.
    for (const char* bad :
         {"abc", "-1", "2026-12-15", "1.5", "", "2026-02-31T00:00:00Z", "2026-12-15T25:00:00Z",
          "0000-00-00T00:00:00Z", "2026-13-01T00:00:00Z", "2026-12-15T10:60:00Z"}) {
      const auto reply = d->get(std::string("/results?since=") + bad);
      EXPECT_EQ(reply.status, 400) << bad;
      EXPECT_EQ(reply.json()["error"]["code"], "BAD_REQUEST") << bad;
    }
  }
  // After a restart the same results are listed, in order, and the count goes on from them.
  auto d = daemon("sim:rate=500,seed=42");
  const json all = d->get("/results?since=0").json();
  ASSERT_EQ(all["results"].size(), 2u) << all.dump(2);
  EXPECT_EQ(all["results"][0]["session_id"], first);
  EXPECT_EQ(all["results"][1]["session_id"], second);
  EXPECT_EQ(all["next_since"], 2);
  collect(*d, 1500);
  ASSERT_EQ(d->post("/fit").status, 200);
  const json third = d->get("/results?since=2").json();
  ASSERT_EQ(third["results"].size(), 1u);
  EXPECT_EQ(third["results"][0]["result_seq"], 3);
}

TEST_F(Fleet, AVerificationIsAResultOfItsOwnForTheCollectorAndTheHookAcrossARestart) {
  const fs::path hook = dir_.path() / "hook.sh", out = dir_.path() / "out";
  fs::create_directories(out);
  // The copy is made beside and renamed in, so a file in `out` is always whole when seen.
  write_text(hook, "#!/bin/sh\ncp \"$1\" " + out.string() + ".part && mv " + out.string() +
                       ".part " + out.string() + "/$(ls " + out.string() + " | wc -l).json\n");
  fs::permissions(hook, fs::perms::owner_all);
  fs::create_directories(state());
  const auto with_hook = [&](const std::string& device) {
    DaemonConfig c;
    c.args = {"--device", device, "--config", config().string(), "--on-result", hook.string()};
    c.state_dir = state();
    auto d = std::make_unique<DaemonProcess>(c);
    d->start();
    EXPECT_TRUE(d->wait_healthy()) << d->log_text();
    return d;
  };
  std::string calibrated, rotation;
  {
    auto d = with_hook("sim:rate=500,seed=47");
    calibrated = collect(*d, 2000);
    ASSERT_EQ(d->post("/fit").status, 200);
    rotation = collect(*d, 2000);
    const auto v = d->post("/verify", R"({"calibration": ")" + calibrated + R"("})");
    ASSERT_EQ(v.status, 200) << v.body;
    const json fresh = d->get("/results?since=1").json();
    ASSERT_EQ(fresh["results"].size(), 1u) << fresh.dump(2);
    const json& entry = fresh["results"][0];
    EXPECT_EQ(entry["kind"], "verification");
    EXPECT_EQ(entry["session_id"], rotation);
    EXPECT_EQ(entry["result_seq"], 2);
    EXPECT_TRUE(entry["verified_at"].is_string());
    EXPECT_EQ(entry["acceptance_pass"], v.json()["acceptance"]["pass"]);
    EXPECT_TRUE(entry["acceptance_pass"].is_boolean());
    EXPECT_EQ(entry["calibration_source"]["session_id"], calibrated);
    EXPECT_EQ(entry["verification"], v.json());
    EXPECT_EQ(fresh["next_since"], 2);
    EXPECT_EQ(d->get("/results").json()["results"][0]["kind"], "fit");
    ASSERT_TRUE(wait_until([&] { return fs::exists(out / "1.json"); }, 30s)) << d->log_text();
    json seen = json::parse(read_text(out / "1.json"));
    EXPECT_EQ(seen["kind"], "verification");
    EXPECT_EQ(seen["result_seq"], 2);
    EXPECT_EQ(seen["calibration_source"]["session_id"], calibrated);
    EXPECT_NE(d->get("/metrics").body.find("\nmagcal_result_hook_runs_total 2\n"),
              std::string::npos);
  }
  // After a restart the verification is still the second result, and the count goes on.
  auto d = with_hook("sim:rate=500,seed=48");
  const json all = d->get("/results?since=0").json();
  ASSERT_EQ(all["results"].size(), 2u) << all.dump(2);
  EXPECT_EQ(all["results"][0]["kind"], "fit");
  EXPECT_EQ(all["results"][1]["kind"], "verification");
  EXPECT_EQ(all["results"][1]["result_seq"], 2);
  EXPECT_EQ(all["next_since"], 2);
  ASSERT_EQ(d->post("/verify", R"({"calibration": "latest"})").status, 200);
  const json third = d->get("/results?since=2").json();
  ASSERT_EQ(third["results"].size(), 1u) << third.dump(2);
  EXPECT_EQ(third["results"][0]["kind"], "verification");
  EXPECT_EQ(third["results"][0]["result_seq"], 3);
}

TEST_F(Fleet, AVerificationStoredBeforeVerificationsHadAResultSeqIsNumberedOnceAndListed) {
  std::string calibrated, rotation;
  json verification;
  {
    auto d = daemon("sim:rate=500,seed=51");
    calibrated = collect(*d, 2000);
    ASSERT_EQ(d->post("/fit").status, 200);
    rotation = collect(*d, 2000);
    const auto v = d->post("/verify", R"({"calibration": ")" + calibrated + R"("})");
    ASSERT_EQ(v.status, 200) << v.body;
    verification = v.json();
  }
  // As a daemon before verifications had a result_seq wrote it.
  const fs::path file = state() / "sessions" / rotation / "verification.json";
  write_text(file,
             json{{"verified_at", "2026-12-01T08:00:00Z"}, {"verification", verification}}.dump(2));
  std::uint64_t numbered = 0;
  {
    auto d = daemon("sim:rate=500,seed=52");
    const json all = d->get("/results?since=0").json();
    ASSERT_EQ(all["results"].size(), 2u) << all.dump(2) << d->log_text();
    EXPECT_EQ(all["results"][0]["kind"], "fit");
    const json& entry = all["results"][1];
    EXPECT_EQ(entry["kind"], "verification");
    EXPECT_EQ(entry["session_id"], rotation);
    EXPECT_EQ(entry["verified_at"], "2026-12-01T08:00:00Z");
    EXPECT_EQ(entry["verification"], verification);
    // Above every stored result_seq (the fit's 1), and written back into the file.
    EXPECT_EQ(entry["result_seq"], 2);
    numbered = entry["result_seq"].get<std::uint64_t>();
    EXPECT_EQ(all["next_since"], numbered);
    EXPECT_NE(d->log_text().find("had no result_seq"), std::string::npos) << d->log_text();
    ASSERT_TRUE(
        wait_until([&] { return read_text(file).find("result_seq") != std::string::npos; }, 10s));
    EXPECT_EQ(json::parse(read_text(file))["result_seq"], numbered);
    EXPECT_EQ(d->status()["storage"]["set_aside"].size(), 0u);
  }
  // The next start keeps that number: a collector sees it once.
  auto d = daemon("sim:rate=500,seed=53");
  const json again = d->get("/results?since=0").json();
  ASSERT_EQ(again["results"].size(), 2u) << again.dump(2);
  EXPECT_EQ(again["results"][1]["result_seq"], numbered);
  EXPECT_EQ(d->get("/results?since=" + std::to_string(numbered)).json()["results"].size(), 0u);
  EXPECT_EQ(d->log_text().find("had no result_seq"), std::string::npos) << d->log_text();
}

TEST_F(Fleet, VerifyANamedSessionAppliesTheCalibrationToThatSessionsSamples) {
  std::string calibrated, rotation, current;
  double rms_before = 0;
  {
    auto d = daemon("sim:rate=500,seed=43");
    calibrated = collect(*d, 2000);
    ASSERT_EQ(d->post("/fit").status, 200);
    rotation = collect(*d, 2000);
    current = collect(*d, 300);  // the current session is another, shorter one
    const auto v =
        d->post("/verify", json{{"calibration", calibrated}, {"session", rotation}}.dump());
    ASSERT_EQ(v.status, 200) << v.body;
    EXPECT_EQ(v.json()["session_id"], rotation);
    EXPECT_EQ(v.json()["samples"]["total"], 2000);
    EXPECT_TRUE(v.json()["acceptance"]["pass"]) << v.json().dump(2);
    rms_before = v.json()["residuals"]["rms"].get<double>();
    // Stored with the verified session, not the current one.
    EXPECT_TRUE(fs::exists(state() / "sessions" / rotation / "verification.json"));
    EXPECT_FALSE(fs::exists(state() / "sessions" / current / "verification.json"));
    // Without "session": the current one.
    const auto plain = d->post("/verify", json{{"calibration", calibrated}}.dump());
    ASSERT_EQ(plain.status, 200) << plain.body;
    EXPECT_EQ(plain.json()["session_id"], current);
    EXPECT_EQ(plain.json()["samples"]["total"], 300);
    // Bad requests.
    const auto unknown = d->post("/verify", R"({"calibration": "latest", "session": "nope"})");
    EXPECT_EQ(unknown.status, 404);
    EXPECT_EQ(unknown.json()["error"]["code"], "NO_SUCH_SESSION");
    EXPECT_EQ(d->post("/verify", R"({"calibration": "latest", "session": 7})").status, 400);
  }
  // Restarted with another unit on the bridge: the old rotation is read back from its file and
  // still passes with the first unit's calibration; the new unit's rotation fails with it.
  const fs::path truth = dir_.path() / "other-unit.json";
  write_text(truth, kOtherUnit);
  auto d = daemon("sim:rate=500,seed=44,truth=" + truth.string());
  const std::string other = collect(*d, 2000);
  const auto again =
      d->post("/verify", json{{"calibration", calibrated}, {"session", rotation}}.dump());
  ASSERT_EQ(again.status, 200) << again.body;
  EXPECT_EQ(again.json()["samples"]["total"], 2000);
  EXPECT_TRUE(again.json()["acceptance"]["pass"]);
  // The file holds the samples to its printed digits: the same residuals to ~1e-6 relative.
  EXPECT_NEAR(again.json()["residuals"]["rms"].get<double>(), rms_before, 1e-6 * rms_before);
  const auto wrong =
      d->post("/verify", json{{"calibration", calibrated}, {"session", other}}.dump());
  ASSERT_EQ(wrong.status, 200) << wrong.body;
  EXPECT_FALSE(wrong.json()["acceptance"]["pass"]);
  const auto failing = failing_checks(wrong.json()["acceptance"]);
  EXPECT_NE(std::find(failing.begin(), failing.end(), "center_max"), failing.end())
      << wrong.json()["acceptance"].dump(2);

  // The same through `magcal verify --daemon`: exit 0 pass, 4 fail naming the checks (the
  // residual default fails beside the configured center_max), 2 for an unknown session or a
  // FILE given as well.
  const std::string url = "http://127.0.0.1:" + std::to_string(d->port());
  const auto pass = run(
      {MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated, "--session", rotation},
      dir_.path());
  EXPECT_EQ(pass.exit_code, 0) << pass.err;
  EXPECT_EQ(json::parse(pass.out)["session_id"], rotation);
  const auto fail =
      run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated, "--session", other},
          dir_.path());
  EXPECT_EQ(fail.exit_code, 4) << fail.err;
  EXPECT_NE(fail.err.find("center_max"), std::string::npos) << fail.err;
  EXPECT_NE(fail.err.find("residual_rms_max"), std::string::npos) << fail.err;
  // --accept overrides the daemon's limits, and the defaults only by naming them: wide sphere
  // limits leave the residual default failing; a wide residual limit too lets the unit pass.
  const std::string wide = "center_max=10,radius_std_max=10,radius_min=0,radius_max=10";
  const auto sphere_only = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated,
                                "--session", other, "--accept", wide},
                               dir_.path());
  EXPECT_EQ(sphere_only.exit_code, 4) << sphere_only.err;
  EXPECT_EQ(failing_checks(json::parse(sphere_only.out)["acceptance"]),
            std::vector<std::string>{"residual_rms_max"});
  const auto lenient = run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated,
                            "--session", other, "--accept", wide + ",residual_rms_max=10"},
                           dir_.path());
  EXPECT_EQ(lenient.exit_code, 0) << lenient.err;
  const auto unknown = run(
      {MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated, "--session", "nope"},
      dir_.path());
  EXPECT_EQ(unknown.exit_code, 2);
  EXPECT_NE(unknown.err.find("NO_SUCH_SESSION"), std::string::npos) << unknown.err;
  EXPECT_EQ(run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", calibrated, "x.csv"},
                dir_.path())
                .exit_code,
            2);
}

// A calibration whose result says gauss while its K and b are in counts (a result edited or
// written by another tool): converted to "gauss", the uT samples of a second rotation land far
// inside the target sphere. POST /verify says so with "field_mismatch", as `magcal verify` does
// offline, and `magcal verify --daemon` exits 4 for it, before its limits' 3; a calibration in
// the samples' own unit verifies cleanly.
TEST_F(Fleet, AVerifyOfACalibrationInAnotherUnitThanItsResultSaysIsAFieldMismatch) {
  std::string mislabelled;
  {
    auto d = daemon("sim:rate=500,seed=46", false, {"--units", "counts"});
    mislabelled = collect(*d, 2000);
    const auto fitted = d->post("/fit");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    ASSERT_EQ(fitted.json()["units"], "counts");
  }
  const fs::path file = state() / "sessions" / mislabelled / "result.json";
  json stored = json::parse(read_text(file));
  stored["result"]["units"] = "gauss";
  write_text(file, stored.dump());

  write_text(config(), "");  // no [acceptance]: the mix-up alone fails the verification
  auto d = daemon("sim:rate=500,seed=47");
  const std::string rotation = collect(*d, 2000);
  const auto mismatch = d->post("/verify", json{{"calibration", mislabelled}}.dump());
  ASSERT_EQ(mismatch.status, 200) << mismatch.body;
  const json m = mismatch.json();
  ASSERT_TRUE(m.contains("field_mismatch")) << m.dump(2);
  ASSERT_TRUE(m.contains("acceptance")) << m.dump(2);
  EXPECT_FALSE(m["acceptance"]["pass"]) << m.dump(2);
  EXPECT_EQ(failing_checks(m["acceptance"]), std::vector<std::string>{"field_mismatch"});
  // ~0.48 G through a K of ~1/520 per count: a sphere of ~1e-3 of the target 1, centred on
  // -K b, whose distance from the origin (the hard iron over the field, ~0.9) alone would pass.
  EXPECT_LT(m["field_mismatch"]["radius_ratio"].get<double>(), 0.01) << m.dump(2);
  EXPECT_EQ(m["field_mismatch"]["limit"], 2.0);
  const std::string message = m["field_mismatch"]["message"];
  EXPECT_NE(message.find("another unit"), std::string::npos) << message;
  EXPECT_NE(message.find("it is in gauss"), std::string::npos) << message;
  // The mix-up fails acceptance, with the reason named, by limits the rest of it passes (the
  // sphere limits cleared: the tiny sphere would fail radius_min).
  const json lenient = {{"radius_std_max", 10},
                        {"center_max", nullptr},
                        {"radius_min", nullptr},
                        {"radius_max", nullptr},
                        {"coverage_min", nullptr}};
  const auto judged =
      d->post("/verify", json{{"calibration", mislabelled}, {"acceptance", lenient}}.dump());
  ASSERT_EQ(judged.status, 200) << judged.body;
  const json acceptance = judged.json()["acceptance"];
  EXPECT_FALSE(acceptance["pass"]) << acceptance.dump(2);
  EXPECT_EQ(failing_checks(acceptance), std::vector<std::string>{"field_mismatch"});
  EXPECT_NE(acceptance["checks"].back()["reason"].get<std::string>().find("another unit"),
            std::string::npos)
      << acceptance.dump(2);
  // Stored like any verification, the mismatch with it.
  const json kept = json::parse(read_text(state() / "sessions" / rotation / "verification.json"));
  EXPECT_TRUE(kept["verification"].contains("field_mismatch")) << kept.dump(2);

  ASSERT_EQ(d->post("/fit").status, 200);
  const auto clean = d->post("/verify", R"({"calibration": "latest"})");
  ASSERT_EQ(clean.status, 200) << clean.body;
  EXPECT_FALSE(clean.json().contains("field_mismatch")) << clean.body;
  // No limits: judged by the default ones, which this unit's own calibration passes.
  EXPECT_TRUE(clean.json()["acceptance"]["pass"]) << clean.body;
  EXPECT_TRUE(clean.json()["acceptance"]["default_limits"]) << clean.body;
  const auto passed =
      d->post("/verify", json{{"calibration", "latest"}, {"acceptance", lenient}}.dump());
  ASSERT_EQ(passed.status, 200) << passed.body;
  EXPECT_TRUE(passed.json()["acceptance"]["pass"]) << passed.body;

  const std::string url = "http://127.0.0.1:" + std::to_string(d->port());
  const auto four =
      run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", mislabelled}, dir_.path());
  EXPECT_EQ(four.exit_code, 4) << four.err;
  EXPECT_NE(four.err.find("another unit"), std::string::npos) << four.err;
  EXPECT_TRUE(json::parse(four.out).contains("field_mismatch")) << four.out;
  const auto zero =
      run({MAGCAL_PATH, "verify", "--daemon", url, "--calibration", "latest"}, dir_.path());
  EXPECT_EQ(zero.exit_code, 0) << zero.err;
  EXPECT_FALSE(json::parse(zero.out).contains("field_mismatch")) << zero.out;
}

TEST_F(Fleet, TheSessionAndEveryExportNameTheSessionTheLabelTheChipAndTheBridge) {
  auto d = daemon("sim:rate=500,seed=45");
  // A label is anyone's text: a comment terminator and a newline in it must stay in the comment.
  const std::string label = "unit */ 7\nint oops;";
  const std::string id = collect(*d, 2000, label);
  const json session = d->get("/sessions/" + id).json();
  EXPECT_EQ(session["bridge"]["kind"], "sim") << session.dump(2);
  EXPECT_EQ(session["chip"], "hmc5883l");
  EXPECT_EQ(session["units"], "uT");
  const auto fitted = d->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  EXPECT_EQ(fitted.json()["session_id"], id);
  EXPECT_EQ(fitted.json()["bridge"], session["bridge"]);
  for (const char* format : {"c", "ardupilot", "px4"}) {
    const auto exported = d->get(std::string("/result?format=") + format);
    ASSERT_EQ(exported.status, 200) << format << ": " << exported.body;
    const std::string& text = exported.body;
    EXPECT_NE(text.find("session: " + id + "\n"), std::string::npos) << text;
    // The chip, then who named it (the exports' tests hold the wording).
    EXPECT_NE(text.find("chip: hmc5883l ("), std::string::npos) << text;
    EXPECT_NE(text.find("bridge: sim"), std::string::npos) << text;
    EXPECT_NE(text.find("label: unit * / 7?int oops;\n"), std::string::npos) << text;
    EXPECT_EQ(text.find("\nint oops;"), std::string::npos) << text;
  }
  // The C export with that label is still one comment and two declarations: a C compiler
  // (something we did not write) says so.
  const fs::path c_file = dir_.path() / "calibration.c";
  write_text(c_file, d->get("/result?format=c").body);
  const auto cc = run({"/usr/bin/cc", "-std=c99", "-Wall", "-Werror", "-c", c_file.string(), "-o",
                       (dir_.path() / "calibration.o").string()},
                      dir_.path());
  EXPECT_EQ(cc.exit_code, 0) << cc.err;
  const auto symbols = run({"/usr/bin/nm", (dir_.path() / "calibration.o").string()}, dir_.path());
  EXPECT_NE(symbols.out.find("mag_K"), std::string::npos) << symbols.out;
  EXPECT_EQ(symbols.out.find("oops"), std::string::npos) << symbols.out;
}

TEST_F(Fleet, APtySessionSaysItsBridgeIsAPtyWithNoUsbIdentity) {
  PtyPair pty;
  auto d = daemon(pty.slave_path());
  const auto started = d->post("/start", R"({"max_samples": 10})");
  ASSERT_EQ(started.status, 201) << started.body;
  const json bridge = started.json()["bridge"];
  EXPECT_EQ(bridge["kind"], "pty") << bridge.dump(2);
  EXPECT_EQ(bridge["path"], pty.slave_path());
  EXPECT_TRUE(bridge["usb"].is_null());
  EXPECT_TRUE(bridge["note"].is_string());
  // Kept in session.json: the same after the daemon's reply is read back from the list.
  const json listed = d->get("/sessions").json()["sessions"][0];
  EXPECT_EQ(listed["bridge"], bridge);
}

TEST_F(Fleet, FitWithAPriorKeepsTheEarlierShapeAndReportsAPriorThatNoLongerFits) {
  std::string full, cap;
  json full_result;
  {
    auto d = daemon("sim:rate=500,seed=46");
    full = collect(*d, 3000);
    const auto fitted = d->post("/fit");
    ASSERT_EQ(fitted.status, 200);
    full_result = fitted.json();
  }
  {
    // The same unit turned through a 40-degree cap only: the prior gives its b back.
    auto d = daemon("sim:rate=500,seed=47,cap=40");
    cap = collect(*d, 3000);
    const auto checked = d->post("/fit", json{{"prior", full}}.dump());
    ASSERT_EQ(checked.status, 200) << checked.body;
    const json r = checked.json();
    EXPECT_EQ(r["prior"]["session_id"], full);
    EXPECT_FALSE(has_issue(r, "PRIOR_MISMATCH")) << r["quality"].dump(2);
    for (std::size_t i = 0; i < 3; ++i) {
      const double db =
          r["calibration"]["b"][i].get<double>() - full_result["calibration"]["b"][i].get<double>();
      // 5 of the b stddevs the re-check reports, each of which is honest (fit_prior_test).
      EXPECT_LT(std::abs(db), 5 * r["calibration"]["b_stddev"][i].get<double>() + 1e-9)
          << "axis " << i << "\n"
          << r["calibration"].dump(2);
    }
    EXPECT_EQ(d->post("/fit", json{{"prior", "latest"}}.dump()).status, 200);
    // Bad priors: not a string 400, unknown 404, another unit's fit 422.
    EXPECT_EQ(d->post("/fit", R"({"prior": 3})").status, 400);
    const auto unknown = d->post("/fit", R"({"prior": "nope"})");
    EXPECT_EQ(unknown.status, 404);
    EXPECT_EQ(unknown.json()["error"]["code"], "NO_RESULT");
    const auto units = d->post("/fit", json{{"prior", full}, {"units", "gauss"}}.dump());
    EXPECT_EQ(units.status, 422) << units.body;
    EXPECT_EQ(units.json()["error"]["code"], "PRIOR_UNITS");
  }
  // Another unit (a different soft iron) on the bridge: the prior no longer fits, said so.
  const fs::path truth = dir_.path() / "soft.json";
  // The simulator's unit with 15 % more sensitivity along y and a 5 % shear (the change
  // fit_prior_test detects): a magnetised part moved next to the sensor.
  // (The default soft iron's inverse with row y times 1.15 and a shear of 0.05 x per y, inverted.)
  write_text(truth, R"({"soft_iron": [[1.05, -0.0514, -0.1181], [0, 0.9221, 0.0251],)"
                    R"( [0, 0, 0.8981]]})");
  {
    auto d = daemon("sim:rate=500,seed=48,cap=60,truth=" + truth.string());
    collect(*d, 3000);
    const auto mismatch = d->post("/fit", json{{"prior", full}}.dump());
    ASSERT_EQ(mismatch.status, 200) << mismatch.body;
    EXPECT_TRUE(has_issue(mismatch.json(), "PRIOR_MISMATCH")) << mismatch.json()["quality"].dump(2);
    EXPECT_EQ(mismatch.json()["quality"]["verdict"], "poor");
    // A 60 deg cap covers too little of the sphere to fit K without the prior.
    EXPECT_EQ(mismatch.json()["quality"].value("prior_remedy", ""), "full_rotation");
  }
  // A damaged result in the state dir is refused as a prior, with the reason.
  const fs::path file = state() / "sessions" / full / "result.json";
  json stored = json::parse(read_text(file));
  stored["result"]["calibration"]["K"] = "three rows";
  write_text(file, stored.dump());
  auto d = daemon("sim:rate=500,seed=49");
  collect(*d, 500);
  const auto bad = d->post("/fit", json{{"prior", full}}.dump());
  EXPECT_EQ(bad.status, 422) << bad.body;
  EXPECT_EQ(bad.json()["error"]["code"], "BAD_PRIOR");
  EXPECT_NE(bad.json()["error"]["message"].get<std::string>().find("calibration.K"),
            std::string::npos);
}

// A fit with a prior keeps the prior's K, so its result has the prior's model; a model or a
// form beside a prior would be dropped, so it is a 400 saying why. "auto", the default model,
// lets the prior decide.
TEST_F(Fleet, FitWithAPriorHasThePriorsModelAndRefusesAModelOrFormBesideIt) {
  auto d = daemon("sim:rate=500,seed=52");
  const std::string id = collect(*d, 3000);
  for (const char* model : {"diagonal", "full"}) {
    ASSERT_EQ(d->post("/fit", json{{"model", model}}.dump()).status, 200);
    const auto checked = d->post("/fit", json{{"prior", "latest"}}.dump());
    ASSERT_EQ(checked.status, 200) << checked.body;
    EXPECT_EQ(checked.json()["calibration"]["model"], model) << checked.body;
    EXPECT_EQ(checked.json()["prior"]["session_id"], id);
    // The newest fit is now the re-check, of the same model: its K is the prior again.
    const auto automatic = d->post("/fit", json{{"prior", "latest"}, {"model", "auto"}}.dump());
    ASSERT_EQ(automatic.status, 200) << automatic.body;
    EXPECT_EQ(automatic.json()["calibration"]["model"], model) << automatic.body;
  }
  for (const json& extra : {json{{"model", "offset"}}, json{{"form", "upper"}},
                            json{{"model", "full"}, {"form", "symmetric"}},
                            json{{"model", "auto"}, {"form", "symmetric"}}}) {
    json body = extra;
    body["prior"] = "latest";
    const auto refused = d->post("/fit", body.dump());
    EXPECT_EQ(refused.status, 400) << refused.body;
    const std::string key = extra.contains("model") && extra["model"] != "auto" ? "model" : "form";
    EXPECT_NE(refused.body.find(key + " does not apply with a prior: the prior's K is kept"),
              std::string::npos)
        << refused.body;
  }
}

TEST_F(Fleet, RunUntilPassStopsAtTheFirstPass) {
  auto d = daemon("sim:rate=500,seed=51");
  const auto r = run(run_args(*d, {"--until-pass", "--attempts", "3", "--until-coverage", "0.8",
                                   "--timeout", "60", "--quiet"}),
                     dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(json::parse(r.out)["acceptance"]["pass"]);
  EXPECT_EQ(d->get("/sessions").json()["sessions"].size(), 1u);
}

TEST_F(Fleet, RunUntilPassGivesUpAfterItsAttemptsWithTheLastFailure) {
  auto d = daemon("sim:rate=500,seed=52,cap=35");
  const auto r = run(run_args(*d, {"--until-pass", "--attempts", "2", "--until-coverage", "0.9",
                                   "--timeout", "3"}),
                     dir_.path());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("attempt 1 of 2 did not pass"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("no pass in 2 attempts"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("coverage_min"), std::string::npos) << r.err;
  EXPECT_FALSE(json::parse(r.out)["acceptance"]["pass"]);
  EXPECT_EQ(d->get("/sessions").json()["sessions"].size(), 2u);
  // Too few samples every time: exit 1 after the attempts, the refusal printed.
  auto slow = daemon("sim:rate=2,seed=53", true);
  const auto refused =
      run(run_args(*slow, {"--until-pass", "--attempts", "2", "--timeout", "0.5", "--quiet"}),
          dir_.path());
  EXPECT_EQ(refused.exit_code, 1) << refused.err;
  EXPECT_TRUE(json::parse(refused.out)["error"]["code"].is_string());
  EXPECT_EQ(run(run_args(*d, {"--until-pass", "--attempts", "0"}), dir_.path()).exit_code, 2);
  EXPECT_EQ(run(run_args(*d, {"--until-pass", "--attempts", "1.5"}), dir_.path()).exit_code, 2);
}
