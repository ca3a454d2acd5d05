// magcald end to end: the real daemon binary reading a real pty (the test plays the bridge with
// BridgeSimulator frames written into the master), driven over real HTTP.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "daemon_harness.hpp"
#include "daemon_on.hpp"
#include "help_text.hpp"
#include "linked_tty.hpp"
#include "magcal/sim/simulator.hpp"
#include "process_run.hpp"
#include "sim_bridge.hpp"
#include "text_files.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

// A count in a body is a whole number however JSON writes it, as /device/config's values are.
TEST(Daemon, StartTakesMaxSamplesAsAWholeNumberHoweverWritten) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  for (const auto& [written, count] :
       std::vector<std::pair<std::string, int>>{{"1e3", 1000}, {"1000.0", 1000}, {"2.5e1", 25}}) {
    SCOPED_TRACE(written);
    const auto started = daemon->post("/start", R"({"max_samples": )" + written + "}");
    ASSERT_EQ(started.status, 201) << started.body;
    EXPECT_EQ(started.json()["max_samples"], count);
    ASSERT_EQ(daemon->post("/stop").status, 200);
  }
  // Each refusal shows the value as JSON reads it back.
  for (const auto& [refused, shown] :
       std::vector<std::pair<std::string, std::string>>{{"1000.5", "1000.5"},
                                                        {"0", "0"},
                                                        {"-5", "-5"},
                                                        {"1e9", "1000000000.0"},
                                                        {"\"1000\"", "\"1000\""}}) {
    SCOPED_TRACE(refused);
    const auto bad = daemon->post("/start", R"({"max_samples": )" + refused + "}");
    EXPECT_EQ(bad.status, 400);
    EXPECT_EQ(bad.json()["error"]["message"],
              "max_samples must be a whole number from 1 to 100000000, not " + shown);
  }
}

TEST(Daemon, CollectStopFitResultAndTheErrorPaths) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  // Nothing yet: 404 for the result, 409 for stop and fit.
  EXPECT_EQ(daemon->get("/result").status, 404);
  EXPECT_EQ(daemon->get("/samples").status, 404);
  EXPECT_EQ(daemon->post("/stop").status, 409);
  EXPECT_EQ(daemon->post("/fit").status, 409);
  EXPECT_EQ(daemon->get("/status").json()["state"], "idle");
  // Bad bodies: 400 with the JSON error shape.
  const auto bad = daemon->post("/start", R"({"max_samples": -5})");
  EXPECT_EQ(bad.status, 400);
  EXPECT_TRUE(bad.json()["error"]["message"].is_string());
  EXPECT_EQ(daemon->post("/start", R"({"lable": "typo"})").status, 400);
  EXPECT_EQ(daemon->post("/start", R"({"auto_stop_coverage": 1.5})").status, 400);

  const auto started = daemon->post("/start", R"({"label": "rig 3"})");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  EXPECT_EQ(started.json()["label"], "rig 3");
  EXPECT_EQ(started.json()["state"], "collecting");
  const auto again = daemon->post("/start");
  EXPECT_EQ(again.status, 409);
  EXPECT_EQ(again.json()["error"]["code"], "ALREADY_COLLECTING");

  // Too few samples to fit: 422 with the refusal, allowed while collecting.
  Bridge bridge;
  bridge.send(pty, 3);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 3; }, 5s));
  const auto refused = daemon->post("/fit");
  EXPECT_EQ(refused.status, 422) << refused.body;
  EXPECT_TRUE(refused.json()["error"]["code"].is_string());

  bridge.send(pty, 797);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 800; }, 10s))
      << daemon->status().dump();
  const auto stopped = daemon->post("/stop");
  ASSERT_EQ(stopped.status, 200);
  EXPECT_EQ(stopped.json()["samples"], 800);
  EXPECT_EQ(stopped.json()["stop_reason"], "requested");
  EXPECT_GT(stopped.json()["coverage"]["fraction"].get<double>(), 0.5);

  EXPECT_EQ(daemon->post("/fit", R"({"model": "ellipse"})").status, 400);
  const auto fitted = daemon->post("/fit", R"({"model": "full", "form": "upper"})");
  ASSERT_EQ(fitted.status, 200) << fitted.body;
  const json result = fitted.json();
  // The simulator's hard iron, recovered from 800 noisy frames, in uT (0.2 uT: ~2 counts at the
  // frames' 1090 LSB/G).
  const auto truth = magcal::sim::true_calibration({}, magcal::protocol::Chip::hmc5883l, 1,
                                                   magcal::Unit::microtesla);
  EXPECT_EQ(result["units"], "uT");
  for (std::size_t i = 0; i < 3; ++i)
    EXPECT_NEAR(result["calibration"]["b"][i].get<double>(), truth.b[i], 0.2) << i;
  EXPECT_EQ(daemon->get("/result").json(), result);
  EXPECT_EQ(daemon->get("/sessions/" + id + "/result").json(), result);
  const auto c_export = daemon->get("/result?format=c");
  EXPECT_EQ(c_export.status, 200);
  EXPECT_NE(c_export.body.find("mag_b"), std::string::npos);
  EXPECT_EQ(daemon->get("/result?format=pdf").status, 400);

  const json status = daemon->status();
  EXPECT_EQ(status["state"], "stopped");
  EXPECT_EQ(status["latest_result"]["session_id"], id);
  EXPECT_EQ(status["latest_result"]["result_seq"], 1);
  EXPECT_EQ(status["counters"]["frames_ok"], 800);
  EXPECT_EQ(status["counters"]["sequence_gaps"], 0);
  EXPECT_EQ(daemon->get("/sessions").json()["sessions"][0]["id"], id);
  EXPECT_EQ(daemon->get("/sessions/" + id).json()["has_result"], true);
  EXPECT_EQ(daemon->get("/sessions/nope").status, 404);
  EXPECT_EQ(daemon->get("/sessions/nope/result").status, 404);
  const auto samples = daemon->get("/samples");
  EXPECT_EQ(samples.body.rfind("# chip: hmc5883l\nx_uT,y_uT,z_uT\n", 0), 0u);
  EXPECT_EQ(std::count(samples.body.begin(), samples.body.end(), '\n'), 802);
  const auto metrics = daemon->get("/metrics").body;
  EXPECT_NE(metrics.find("magcal_frames_ok_total 800\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("magcal_device_connected 1\n"), std::string::npos);
  EXPECT_NE(metrics.find("magcal_storage_ok 1\n"), std::string::npos);
}

// The daemon's part of /metrics (before the HTTP layer's, whose request counts follow the
// harness's polling), its two clock readings masked.
std::string daemon_metrics(const std::string& metrics) {
  std::istringstream lines(metrics.substr(0, metrics.find("# HELP magcal_http_")));
  std::string text;
  for (std::string line; std::getline(lines, line);) {
    for (const char* timed : {"magcal_last_frame_age_seconds ", "magcal_uptime_seconds "})
      if (line.rfind(timed, 0) == 0) line = std::string(timed) + "X";
    text += line + "\n";
  }
  return text;
}

// /metrics word for word, on a daemon with a fitted session and a hook: every family's HELP,
// TYPE and value, in order, as written before the daemon's metrics became one table
// (metrics_with_a_session.prom; a metric added or changed on purpose changes it there too).
TEST(Daemon, MetricsOfADaemonWithASessionAreWrittenAsBefore) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path(), {"--stale-after", "3600", "--on-result", "/bin/true"});
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(7);
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  std::string metrics;
  ASSERT_TRUE(wait_until(
      [&] {
        metrics = daemon->get("/metrics").body;
        return metrics.find("magcal_result_hook_runs_total 1\n") != std::string::npos;
      },
      10s))
      << metrics;
  const std::string golden = read_text(MAGCAL_METRICS_GOLDEN);
  EXPECT_EQ(daemon_metrics(metrics), golden.substr(golden.find("# HELP ")));
}

TEST(Daemon, ResultAndSamplesIdenticalAfterRestart) {
  PtyPair pty;
  TempDir state("magcald-state");
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge(7);
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200);
  const auto samples_before = daemon->get("/samples").body;
  const auto sessions_before = daemon->get("/sessions").json();
  daemon->send_signal(SIGTERM);
  const auto status = daemon->wait_exit(5s);
  ASSERT_TRUE(status);
  EXPECT_EQ(exit_code(*status), 0) << daemon->log_text();

  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  EXPECT_EQ(daemon->get("/result").json(), fitted.json());
  EXPECT_EQ(daemon->get("/samples").body, samples_before);
  EXPECT_EQ(daemon->get("/sessions").json(), sessions_before);
  EXPECT_EQ(daemon->status()["latest_result"]["result_seq"], 1);
  // The next fit gets the next sequence number.
  ASSERT_EQ(daemon->post("/fit").status, 200);
  EXPECT_EQ(daemon->status()["latest_result"]["result_seq"], 2);
}

TEST(Daemon, ARemovedSessionsFitIsNotTheResultAfterRestart) {
  PtyPair pty;
  TempDir state("magcald-state");
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  Bridge bridge(7);
  std::vector<std::string> ids;
  std::vector<json> fits;
  for (int i = 0; i < 2; ++i) {
    const auto started = daemon->post("/start", R"({"label": "unit)" + std::to_string(i) + "\"}");
    ASSERT_EQ(started.status, 201) << started.body;
    ids.push_back(started.json()["id"].get<std::string>());
    bridge.send(pty, 600);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    const auto fitted = daemon->post("/fit");
    ASSERT_EQ(fitted.status, 200) << fitted.body;
    fits.push_back(fitted.json());
  }
  const auto restart = [&] {
    daemon->send_signal(SIGTERM);
    ASSERT_TRUE(daemon->wait_exit(5s));
    start_healthy(*daemon);
    ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  };

  // Removing its directory is how an operator deletes a session.
  fs::remove_all(state.path() / "sessions" / ids[1]);
  restart();
  EXPECT_EQ(daemon->get("/sessions/" + ids[1]).status, 404);
  EXPECT_EQ(daemon->get("/result").json(), fits[0]) << "the newest fit of a session still there";
  EXPECT_EQ(daemon->status()["latest_result"]["session_id"], ids[0]);
  const auto exported = daemon->get("/result?format=ardupilot");
  EXPECT_NE(exported.body.find("# session: " + ids[0]), std::string::npos) << exported.body;
  EXPECT_EQ(exported.body.find(ids[1]), std::string::npos) << exported.body;
  EXPECT_NE(daemon->log_text().find("latest_result.json is the fit of session " + ids[1]),
            std::string::npos)
      << daemon->log_text();

  fs::remove_all(state.path() / "sessions" / ids[0]);
  restart();
  const auto none = daemon->get("/result");
  EXPECT_EQ(none.status, 404) << none.body;
  EXPECT_EQ(none.json()["error"]["code"], "NO_RESULT");
  EXPECT_EQ(daemon->get("/result?format=c").status, 404);
  EXPECT_TRUE(daemon->status()["latest_result"].is_null());
  // The removed fits' numbers stay taken.
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201);
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  ASSERT_EQ(daemon->post("/fit").status, 200);
  EXPECT_EQ(daemon->status()["latest_result"]["result_seq"], 3);
}

// A script that fits unit B and downloads /result must never write unit A's calibration: with
// the newest session unfitted, or its fit refused, /result says so and names the older fit.
TEST(Daemon, ResultAnswersForTheNewestSessionOnlyAndSaysWhyItHasNone) {
  PtyPair pty;
  TempDir state("magcald-state");
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  Bridge bridge(11);
  const auto first = daemon->post("/start", R"({"label": "unit A"})");
  ASSERT_EQ(first.status, 201) << first.body;
  const std::string older = first.json()["id"];
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto fitted = daemon->post("/fit");
  ASSERT_EQ(fitted.status, 200) << fitted.body;

  const auto second = daemon->post("/start", R"({"label": "unit B", "max_samples": 5})");
  ASSERT_EQ(second.status, 201) << second.body;
  const std::string newest = second.json()["id"];
  bridge.send(pty, 5);
  ASSERT_TRUE(wait_until([&] { return daemon->status()["state"] == "stopped"; }, 10s))
      << daemon->status().dump();
  const std::string older_route = "GET /sessions/" + older + "/result serves the older session";
  const auto unfitted = daemon->get("/result");
  EXPECT_EQ(unfitted.status, 404) << unfitted.body;
  EXPECT_EQ(unfitted.json()["error"]["code"], "NO_RESULT");
  const std::string none_asked = unfitted.json()["error"]["message"];
  EXPECT_NE(none_asked.find("the newest session, " + newest + ", has no fit yet"),
            std::string::npos)
      << none_asked;
  EXPECT_NE(none_asked.find(older_route), std::string::npos) << none_asked;

  const auto refused = daemon->post("/fit");
  ASSERT_EQ(refused.status, 422) << refused.body;
  ASSERT_EQ(refused.json()["error"]["code"], "TOO_FEW_SAMPLES");
  const std::string why = "its last fit was refused (TOO_FEW_SAMPLES: " +
                          refused.json()["error"]["message"].get<std::string>() + ")";
  for (const char* route : {"/result", "/result?format=ardupilot", "/result?format=c",
                            "/result?format=px4&external=true"}) {
    const auto reply = daemon->get(route);
    EXPECT_EQ(reply.status, 404) << route << ": " << reply.body;
    EXPECT_EQ(reply.body.find("# session:"), std::string::npos) << route << ": " << reply.body;
    const std::string message = reply.json()["error"]["message"];
    EXPECT_NE(message.find("the newest session, " + newest + ", has no fit: " + why),
              std::string::npos)
        << route << ": " << message;
    EXPECT_NE(message.find(older_route), std::string::npos) << route << ": " << message;
  }
  // The older fit is still served by its own session, and still the newest fit /status names.
  EXPECT_EQ(daemon->get("/sessions/" + older + "/result").json(), fitted.json());
  EXPECT_EQ(daemon->status()["latest_result"]["session_id"], older);

  // A refusal is not kept across a restart: the session then has no fit yet.
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(5s));
  start_healthy(*daemon);
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 10s)) << daemon->log_text();
  const auto restarted = daemon->get("/result");
  EXPECT_EQ(restarted.status, 404) << restarted.body;
  EXPECT_NE(restarted.body.find("the newest session, " + newest + ", has no fit yet"),
            std::string::npos)
      << restarted.body;

  // A newest session that is fitted is the result, and a refused refit leaves its fit so.
  ASSERT_EQ(daemon->post("/start", R"({"label": "unit C"})").status, 201);
  bridge.send(pty, 600);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto third = daemon->post("/fit");
  ASSERT_EQ(third.status, 200) << third.body;
  EXPECT_EQ(daemon->post("/fit", R"({"prior": "no-such-session"})").status, 404);
  EXPECT_EQ(daemon->get("/result").json(), third.json());
}

// A label is anyone's UTF-8: every export of it decodes as UTF-8, the ArduPilot one too, whose
// comment lines are wrapped at 97 bytes.
TEST(Daemon, EveryExportOfALabelOfMultiByteCharactersIsUtf8) {
  PtyPair pty;
  auto daemon = daemon_on(pty.slave_path());
  Bridge bridge(13);
  std::string accents;  // 200 bytes of 2-byte characters, and 190 of 1-, 2-, 3- and 4-byte ones
  for (int i = 0; i < 100; ++i) accents += "\u00e9";
  std::string mixed = "x";
  while (mixed.size() < 190) mixed += "\u00e9\u20ac\U0001D11E";
  for (const std::string& label : {accents, mixed}) {
    const auto started = daemon->post("/start", json{{"label", label}}.dump());
    ASSERT_EQ(started.status, 201) << started.body;
    bridge.send(pty, 600);
    ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 600; }, 10s));
    ASSERT_EQ(daemon->post("/stop").status, 200);
    ASSERT_EQ(daemon->post("/fit").status, 200);
    EXPECT_EQ(daemon->get("/result").json()["label"], label);
    for (const char* format : {"c", "ardupilot", "px4"}) {
      const auto exported = daemon->get(std::string("/result?format=") + format);
      ASSERT_EQ(exported.status, 200) << format << ": " << exported.body;
      EXPECT_TRUE(is_utf8(exported.body)) << format << ":\n" << exported.body;
      // The C and PX4 comments never wrap: the label is on its line whole.
      if (std::string(format) != "ardupilot") {
        EXPECT_NE(exported.body.find("label: " + label + "\n"), std::string::npos) << exported.body;
      }
    }
  }
}

TEST(Daemon, SigtermMidSessionExitsCleanlyAndLosesNothing) {
  PtyPair pty;
  TempDir state("magcald-state");
  auto daemon = daemon_on(pty.slave_path(), {}, state.path());
  ASSERT_EQ(daemon->post("/start").status, 201);
  Bridge bridge;
  bridge.send(pty, 450);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 450; }, 10s));
  daemon->send_signal(SIGTERM);
  // Bounded generously (a stop takes tens of ms): a loaded machine must not fail it.
  const auto status = daemon->wait_exit(30s);
  ASSERT_TRUE(status) << "still running 30 s after SIGTERM";
  EXPECT_EQ(exit_code(*status), 0) << daemon->log_text();

  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  const json session = daemon->status()["session"];
  EXPECT_EQ(session["samples"], 450);
  EXPECT_EQ(session["state"], "stopped");
  EXPECT_EQ(session["stop_reason"], "daemon_restart");
}

TEST(Daemon, DeviceAbsentAtStartIsWaitedFor) {
  LinkedTty tty("magcald-link");
  tty.unplug();  // not plugged in yet when magcald starts
  DaemonConfig config;
  config.args = {"--device", tty.path().string(), "--reconnect-max", "0.2"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  EXPECT_FALSE(connected(daemon));
  EXPECT_NE(daemon.status()["device"]["error"].get<std::string>().find("No such file"),
            std::string::npos);
  tty.plug();
  EXPECT_TRUE(wait_until([&] { return connected(daemon); }, 3s));
}

// Waiting for such a path at start would wait forever: no bridge is plugged in behind a file.
TEST(Daemon, ADevicePathThatCanNeverBeASerialPortIsRefusedAtStartSayingWhatItIs) {
  TempDir temp("magcald-kind");
  const fs::path dir = fs::canonical(temp.path());  // as the message names it, after symlinks
  const fs::path capture = dir / "capture.csv";
  std::ofstream(capture) << "x,y,z\n1,2,3\n";
  const fs::path link = dir / "bridge";  // the udev-style link, to a capture file
  fs::create_symlink(capture, link);
  const fs::path fifo = dir / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const struct {
    std::string device;
    std::string said;
  } cases[] = {
      {capture.string(), capture.string() + " is a regular file, not a serial port"},
      {link.string(),
       link.string() + " (-> " + capture.string() + ") is a regular file, not a serial port"},
      {dir.string(), dir.string() + " is a directory, not a serial port"},
      {fifo.string(), fifo.string() + " is a FIFO, not a serial port"},
      {"/dev/null", "/dev/null is a character device that is not a tty, not a serial port"},
  };
  for (const auto& each : cases) {
    SCOPED_TRACE(each.device);
    DaemonConfig config;
    config.args = {"--device", each.device};
    DaemonProcess daemon(config);
    daemon.start();
    const auto status = daemon.wait_exit(5s);
    ASSERT_TRUE(status) << "still running: " << daemon.log_text();
    EXPECT_EQ(exit_code(*status), 2) << daemon.log_text();
    const std::string log = daemon.log_text();
    EXPECT_NE(log.find("--device " + each.said + "; --device takes a serial port"),
              std::string::npos)
        << log;
    EXPECT_NE(log.find("or sim[:key=value,...]; a capture file goes to `magcal fit` or `magcal "
                       "decode`"),
              std::string::npos)
        << log;
    EXPECT_EQ(log.find("waiting for the device"), std::string::npos) << log;
  }
}

// After start the same path is a replug gone wrong (a udev rename, a file copied over the
// link): magcald says what is there and waits for a tty, as for an unplug.
TEST(Daemon, AFileWhereTheDeviceWasIsSaidInStatusAndTheTtyPluggedBackResumes) {
  LinkedTty tty("magcald-kind-link");
  auto daemon = daemon_on(tty.path().string(), {"--reconnect-max", "0.2"});
  const auto started = daemon->post("/start");
  ASSERT_EQ(started.status, 201) << started.body;
  Bridge bridge(3);
  bridge.send(tty.pty(), 10);
  ASSERT_TRUE(wait_until([&] { return session_samples(*daemon) == 10; }, 5s));

  tty.unplug();
  std::ofstream(tty.path()) << "x,y,z\n";
  const std::string said = tty.path().string() + " is a regular file, not a serial port";
  json status;
  EXPECT_TRUE(wait_until(
      [&] {
        status = daemon->status();
        return status.is_object() && status["device"]["error"] == said;
      },
      5s))
      << status.dump();
  EXPECT_FALSE(status["device"]["connected"]);
  EXPECT_TRUE(daemon->running());
  EXPECT_NE(daemon->log_text().find(said), std::string::npos) << daemon->log_text();

  fs::remove(tty.path());
  tty.plug();
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 5s)) << daemon->log_text();
  bridge.send(tty.pty(), 10);
  EXPECT_TRUE(wait_until([&] { return session_samples(*daemon) == 20; }, 5s));
  status = daemon->status();
  EXPECT_EQ(status["session"]["id"], started.json()["id"]);
  EXPECT_EQ(status["session"]["state"], "collecting");
  EXPECT_TRUE(status["device"]["error"].is_null()) << status.dump();
}

TEST(Daemon, SecondDaemonOnTheSameDeviceGetsAClearErrorAndWaits) {
  PtyPair pty;
  auto first = daemon_on(pty.slave_path());
  DaemonConfig config;
  config.args = {"--device", pty.slave_path()};
  DaemonProcess second(config);
  start_healthy(second);
  // Which check refuses it depends on who runs the test: the first daemon's TIOCEXCL stops an
  // open without CAP_SYS_ADMIN ("in exclusive use by another process"); root passes that and
  // meets its lock ("in use by another process").
  EXPECT_TRUE(wait_until(
      [&] {
        const json status = second.status();
        return status.is_object() && status["device"]["error"].is_string() &&
               status["device"]["error"].get<std::string>().find("use by another process") !=
                   std::string::npos;
      },
      5s))
      << second.log_text();
  EXPECT_FALSE(connected(second));
  EXPECT_TRUE(connected(*first));
}

namespace {

// magcald started with `conf` and then `extra`, as every config-file test starts it; the caller
// waits for what it expects (health, or an exit).
std::unique_ptr<DaemonProcess> daemon_with_config(const fs::path& conf,
                                                  const std::vector<std::string>& extra = {}) {
  DaemonConfig config;
  config.args = {"--config", conf.string()};
  config.args.insert(config.args.end(), extra.begin(), extra.end());
  auto daemon = std::make_unique<DaemonProcess>(config);
  daemon->start();
  return daemon;
}

// The log of a magcald that `conf` stops at start-up; fails the test unless it exits with 2, the
// daemon's exit code for a usage error.
std::string refusal_log(const fs::path& conf) {
  auto daemon = daemon_with_config(conf);
  const auto status = daemon->wait_exit(5s);
  EXPECT_TRUE(status) << "still running: " << daemon->log_text();
  if (status) {
    EXPECT_EQ(exit_code(*status), 2) << daemon->log_text();
  }
  return daemon->log_text();
}

}  // namespace

TEST(Daemon, ConfigFileErrorsAreNamedAndFlagsOverrideTheFile) {
  TempDir dir("magcald-conf");
  const fs::path conf = dir.path() / "magcald.conf";
  std::ofstream(conf) << "# test\nstale-after = 0.3\nbaud = 9600x\n";
  const std::string refused = refusal_log(conf);
  EXPECT_EQ(refused.rfind("<3>magcald: " + conf.string() + ":3: bad value '9600x' for 'baud'", 0),
            0u)
      << refused;
  // The command line was right: the message alone, one line per try under Restart=on-failure.
  EXPECT_EQ(std::count(refused.begin(), refused.end(), '\n'), 1) << refused;
  EXPECT_EQ(refused.find("usage:"), std::string::npos) << refused;
  // A bad flag is a usage error, and says so.
  std::ofstream(conf) << "stale-after = 0.3\n";
  auto flag = daemon_with_config(conf, {"--baud", "9600x"});
  const auto flag_status = flag->wait_exit(5s);
  ASSERT_TRUE(flag_status) << flag->log_text();
  EXPECT_EQ(exit_code(*flag_status), 2);
  EXPECT_NE(flag->log_text().find("option --baud: bad value '9600x' for 'baud'"), std::string::npos)
      << flag->log_text();
  EXPECT_NE(flag->log_text().find("\n<3>usage: magcald [options]\n"), std::string::npos)
      << flag->log_text();

  // The file names a device that is not there; the flag's device wins.
  PtyPair pty;
  std::ofstream(conf) << "device = /nonexistent/tty\nstale-after = 0.3\n";
  auto good = daemon_with_config(conf, {"--device", pty.slave_path()});
  ASSERT_TRUE(good->wait_healthy()) << good->log_text();
  EXPECT_TRUE(wait_until([&] { return connected(*good); }, 5s));
  EXPECT_EQ(good->status()["device"]["path"], pty.slave_path());
  // And the file's stale-after took effect: nothing was sent, so it turns stale fast.
  EXPECT_TRUE(wait_until([&] { return good->status()["device"]["stale"] == true; }, 3s));
}

// Beyond loopback without a token: refused with every way a token can be given, the systemd
// credential the packaged unit uses included, as --help's line for --listen names them.
TEST(Daemon, AListenerBeyondLoopbackWithoutATokenIsRefusedNamingEveryWayToGiveOne) {
  const std::string ways =
      "--token-file FILE or --token-credential NAME (a systemd credential, LoadCredential=)";
  DaemonConfig config;
  config.add_listen = false;
  config.args = {"--device", "sim", "--listen", "0.0.0.0:0"};
  DaemonProcess daemon(config);
  daemon.start();
  const auto status = daemon.wait_exit(10s);
  ASSERT_TRUE(status) << daemon.log_text();
  EXPECT_EQ(exit_code(*status), 2) << daemon.log_text();
  EXPECT_NE(daemon.log_text().find("--listen: refusing to listen on '0.0.0.0' without a token: "
                                   "a listener beyond loopback needs a bearer token; give one "
                                   "with " +
                                   ways),
            std::string::npos)
      << daemon.log_text();

  TempDir scratch("magcald-help");
  const RunResult help = run({magcald_path().string(), "--help"}, scratch.path(), 10s);
  EXPECT_EQ(help.exit_code, 0) << help.err;
  EXPECT_NE(words_of(help.out).find("beyond loopback give a token with " + ways), std::string::npos)
      << help.out;

  // From the config file: the refusal names the key, the file and the line.
  const fs::path conf = scratch.path() / "magcald.conf";
  std::ofstream(conf) << "# lab\nlisten = 0.0.0.0:0\n";
  DaemonConfig from_file;
  from_file.add_listen = false;
  from_file.args = {"--device", "sim", "--config", conf.string()};
  DaemonProcess configured(from_file);
  configured.start();
  const auto configured_status = configured.wait_exit(10s);
  ASSERT_TRUE(configured_status) << configured.log_text();
  EXPECT_EQ(exit_code(*configured_status), 2) << configured.log_text();
  EXPECT_NE(configured.log_text().find(conf.string() +
                                       ":2: listen: refusing to listen on '0.0.0.0' without a "
                                       "token"),
            std::string::npos)
      << configured.log_text();
}

// --help names the documentation where this build's `cmake --install` puts it.
TEST(Daemon, HelpNamesTheDocumentationWhereThisBuildInstallsIt) {
  TempDir scratch("magcald-help");
  const RunResult help = run({magcald_path().string(), "--help"}, scratch.path(), 10s);
  EXPECT_EQ(help.exit_code, 0) << help.err;
  EXPECT_NE(
      words_of(help.out).find(std::string("Documentation: ") + MAGCAL_DOC_DIR + "/magcald.md"),
      std::string::npos)
      << help.out;
}

TEST(Daemon, AConfigKeySetTwiceStopsStartUpAndALeadingByteOrderMarkDoesNot) {
  TempDir dir("magcald-conf");
  const fs::path conf = dir.path() / "magcald.conf";
  std::ofstream(conf) << "stale-after = 0.3\nbaud = 9600\nstale-after = 5\n";
  const std::string refused = refusal_log(conf);
  EXPECT_NE(refused.find(conf.string() + ":3: key 'stale-after' is set twice, on lines 1 and 3"),
            std::string::npos)
      << refused;

  // As a Windows editor saves it: the mark, then the first key, which takes effect.
  PtyPair pty;
  std::ofstream(conf) << "\xEF\xBB\xBF"
                         "device = "
                      << pty.slave_path() << "\n";
  auto bom = daemon_with_config(conf);
  ASSERT_TRUE(bom->wait_healthy()) << bom->log_text();
  EXPECT_EQ(bom->status()["device"]["path"], pty.slave_path());
}

TEST(Daemon, TellsSystemdReadyStatusAndWatchdog) {
  TempDir dir("magcald-notify");
  const fs::path socket_path = dir.path() / "notify.sock";
  const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  struct sockaddr_un address {};
  address.sun_family = AF_UNIX;
  std::snprintf(address.sun_path, sizeof address.sun_path, "%s", socket_path.c_str());
  ASSERT_EQ(bind(fd, reinterpret_cast<struct sockaddr*>(&address), sizeof address), 0);
  struct timeval timeout = {0, 200'000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);

  DaemonConfig config;
  config.args = {"--device", "sim:rate=50"};
  config.env = {"NOTIFY_SOCKET=" + socket_path.string(), "WATCHDOG_USEC=400000"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  std::string all;
  wait_until(
      [&] {
        char buffer[512];
        const ssize_t n = recv(fd, buffer, sizeof buffer, 0);
        if (n > 0) all += std::string(buffer, static_cast<std::size_t>(n)) + "\n";
        return all.find("WATCHDOG=1") != std::string::npos &&
               all.find("STATUS=device sim:rate=50 connected") != std::string::npos;
      },
      5s);
  ::close(fd);
  EXPECT_NE(all.find("READY=1"), std::string::npos) << all;
  EXPECT_NE(all.find("WATCHDOG=1"), std::string::npos) << all;
  EXPECT_NE(all.find("STATUS=device sim:rate=50 connected"), std::string::npos) << all;
}

TEST(Daemon, BuiltInSimulatorStreamsThroughThePty) {
  DaemonConfig config;
  config.args = {"--device", "sim:rate=200,seed=3"};
  DaemonProcess daemon(config);
  start_healthy(daemon);
  ASSERT_EQ(daemon.post("/start", R"({"max_samples": 300})").status, 201);
  ASSERT_TRUE(wait_until([&] { return daemon.status()["state"] == "stopped"; }, 10s));
  const json status = daemon.status();
  EXPECT_EQ(status["session"]["stop_reason"], "max_samples");
  EXPECT_EQ(status["session"]["samples"], 300);
  EXPECT_EQ(status["device"]["format"], "binary");  // detected by --format auto
  EXPECT_EQ(status["counters"]["sequence_gaps"], 0);
  EXPECT_EQ(daemon.post("/fit").status, 200);
  // A bad sim spec is a configuration error.
  DaemonConfig bad_config;
  bad_config.args = {"--device", "sim:rate=fast"};
  DaemonProcess bad(bad_config);
  bad.start();
  const auto exit_status = bad.wait_exit(5s);
  ASSERT_TRUE(exit_status);
  EXPECT_EQ(exit_code(*exit_status), 2) << bad.log_text();
  // So is a key given twice, as in the config file: neither chip is taken silently.
  DaemonConfig twice_config;
  twice_config.args = {"--device", "sim:chip=qmc5883l,chip=hmc5883l"};
  DaemonProcess twice(twice_config);
  twice.start();
  const auto twice_status = twice.wait_exit(5s);
  ASSERT_TRUE(twice_status);
  EXPECT_EQ(exit_code(*twice_status), 2) << twice.log_text();
  EXPECT_NE(twice.log_text().find("sim spec: key 'chip' is given twice"), std::string::npos)
      << twice.log_text();
}
