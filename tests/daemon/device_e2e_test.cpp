// The bridge's commands end to end: the real magcald, its real HTTP server, and either the
// built-in simulator behind a pty (--device sim, which answers commands as the firmware does)
// or the test itself playing a bridge on a pty (one that answers only what the test lets it).
#include <grp.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <ctime>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <sstream>
#include <thread>

#include "daemon_harness.hpp"
#include "magcal/protocol/command.hpp"
#include "magcal/protocol/frame.h"
#include "process_run.hpp"
#include "pty_commands.hpp"
#include "sim_bridge.hpp"
#include "text_files.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;

namespace {

std::unique_ptr<DaemonProcess> start_daemon(std::vector<std::string> args) {
  DaemonConfig config;
  config.args = std::move(args);
  auto daemon = std::make_unique<DaemonProcess>(config);
  daemon->start();
  if (!daemon->wait_healthy(30s)) throw std::runtime_error("magcald did not come up");
  return daemon;
}

// A state dir owned by nobody, for a daemon run as nobody (kAsNobody): permissions then bind it
// as they bind a service user, where root (CI) would pass every check.
fs::path nobody_state_dir(const TempDir& dir) {
  fs::permissions(dir.path(), fs::perms(0755));
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  if (::chown(state.c_str(), kNobody, kNobody) != 0)
    throw std::runtime_error("cannot chown " + state.string());
  return state;
}

// magcald as nobody on `state`, reading the simulated sensor.
DaemonConfig nobody_on_sim(const fs::path& state) {
  DaemonConfig config;
  config.args = {"--device", "sim:rate=75"};
  config.state_dir = state;
  config.command_prefix = kAsNobody;
  return config;
}

// A bridge played by the test on a pty: it answers identify (and only that), so the self-test
// times out into a 504; a text device has no commands at all (501).
class PlayedBridge {
 public:
  // Reads what magcald wrote to the slave; answers identify, keeps the rest unanswered.
  void serve(PtyPair& pty, std::uint8_t gain_code, int wait_ms = 0) {
    struct pollfd ready {};
    ready.fd = pty.master_fd();
    ready.events = POLLIN;
    while (::poll(&ready, 1, wait_ms) == 1 && (ready.revents & POLLIN) != 0) {
      std::uint8_t buffer[256];
      const ssize_t n = ::read(pty.master_fd(), buffer, sizeof buffer);
      if (n <= 0) return;
      std::vector<magcal::protocol::CommandFrame> frames;
      parser_.feed(buffer, static_cast<std::size_t>(n), frames);
      for (const auto& frame : frames) {
        ++commands_seen_;
        if (frame.command != MAGCAL_CMD_IDENTIFY) continue;
        const std::uint8_t payload[MAGCAL_IDENTIFY_PAYLOAD] = {
            1, 0, MAGCAL_CHIP_HMC5883L, 'H', '4', '3', 75, gain_code, 1};
        std::vector<std::uint8_t> ack(MAGCAL_ACK_MAX_SIZE);
        ack.resize(magcal_ack_encode(ack.data(), frame.sequence, frame.command, MAGCAL_ACK_OK,
                                     payload, sizeof payload));
        pty.write(ack);
      }
    }
  }
  // One HMC5883L frame with x, y, z counts at `gain_code`.
  void frame(PtyPair& pty, std::uint8_t gain_code, std::int16_t x, std::int16_t y, std::int16_t z) {
    std::uint8_t registers[6];
    magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, x, y, z);
    std::vector<std::uint8_t> bytes(MAGCAL_FRAME_SIZE);
    magcal_frame_encode(bytes.data(), sequence_++, MAGCAL_CHIP_HMC5883L, gain_code, registers);
    pty.write(bytes);
  }
  unsigned commands_seen() const { return commands_seen_; }

 private:
  magcal::protocol::CommandParser parser_;
  unsigned commands_seen_ = 0;
  std::uint16_t sequence_ = 0;
};

// The simulator's identify answer shows in /status once the connect-time identify came back.
bool bridge_known(const DaemonProcess& daemon) {
  const json status = daemon.status();
  return status.is_object() && status["device"]["bridge"].is_object();
}

// Plays `bridge` on `pty` until the daemon's connect-time identify was answered and shows in
// /status: the played bridge answers only while the test reads the pty.
bool serve_until_known(PtyPair& pty, const DaemonProcess& daemon, PlayedBridge& bridge) {
  return wait_until(
      [&] {
        bridge.serve(pty, 1);
        return bridge_known(daemon);
      },
      20s);
}

// Reads what magcald writes to the device until a command frame came: the port is open (its
// open flushes the line) and the identify sent on connect is in `commands`.
bool wait_for_command(PtyPair& pty, std::vector<magcal::protocol::CommandFrame>& commands) {
  magcal::testing::PtyCommands written(pty);
  return wait_until(
      [&] {
        for (auto& frame : written.new_frames()) commands.push_back(std::move(frame));
        return !commands.empty();
      },
      20s);
}

TEST(DeviceApi, TheSimulatorIdentifiesAndChangesRateBetweenSessions) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s));
  EXPECT_EQ(daemon->status()["device"]["bridge"]["chip"], "hmc5883l");

  auto reply = daemon->get("/device");
  ASSERT_EQ(reply.status, 200) << reply.body;
  json device = reply.json();
  EXPECT_EQ(device["firmware"], "1.0");
  EXPECT_EQ(device["chip"], "hmc5883l");
  EXPECT_EQ(device["chip_id"], "483433");  // "H43"
  EXPECT_EQ(device["rate_hz"], 75);
  EXPECT_FALSE(device.contains("simulated_rate")) << device.dump();  // a rate the chip has
  EXPECT_EQ(device["range"], 1);
  EXPECT_EQ(device["range_ga"], 1.3);
  EXPECT_EQ(device["lsb_per_gauss"], 1090);
  // The values a client may offer: the datasheet's rates and the eight CRB gain codes.
  EXPECT_EQ(device["supported"]["rates_hz"], json::parse("[15, 30, 75, 160]"));
  ASSERT_EQ(device["supported"]["ranges"].size(), 8u);
  EXPECT_EQ(device["supported"]["ranges"][5]["range"], 5);
  EXPECT_EQ(device["supported"]["ranges"][5]["range_ga"], 4.7);
  std::printf("e2e identify round trip through magcald and the sim's pty: %.2f ms\n",
              device["round_trip_ms"].get<double>());

  reply = daemon->post("/device/config", R"({"rate_hz": 160})");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_EQ(reply.json()["rate_hz"], 160);
  // The new rate shows in the session's measured rate.
  ASSERT_EQ(daemon->post("/start", "{}").status, 201);
  ASSERT_TRUE(wait_until(
      [&] {
        const json s = daemon->status()["session"];
        return s.is_object() && s["samples"].get<std::uint64_t>() > 500;
      },
      30s));
  const double rate = daemon->status()["session"]["rate_hz"].get<double>();
  EXPECT_NEAR(rate, 160, 25) << "session rate after set rate 160";

  // While collecting: 409; values the chip lacks: 400; malformed: 400.
  reply = daemon->post("/device/config", R"({"rate_hz": 75})");
  EXPECT_EQ(reply.status, 409) << reply.body;
  EXPECT_EQ(reply.json()["error"]["code"], "COLLECTING");
  ASSERT_EQ(daemon->post("/stop").status, 200);
  reply = daemon->post("/device/config", R"({"rate_hz": 123})");
  EXPECT_EQ(reply.status, 400) << reply.body;
  EXPECT_EQ(reply.json()["error"]["code"], "UNSUPPORTED_VALUE");
  reply = daemon->post("/device/config", R"({"range": 9})");
  EXPECT_EQ(reply.status, 400) << reply.body;
  reply = daemon->post("/device/config", R"({"rate": 75})");
  EXPECT_EQ(reply.status, 400) << reply.body;
  reply = daemon->post("/device/config", R"({"rate_hz": "fast"})");
  EXPECT_EQ(reply.status, 400) << reply.body;
  reply = daemon->post("/device/config", R"({"range": 5})");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_EQ(reply.json()["range"], 5);
  EXPECT_EQ(reply.json()["range_ga"], 4.7);
}

TEST(DeviceApi, SelfTestPassesOnTheHealthySimulatorAndIsKeptWithTheSession) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  EXPECT_EQ(daemon->status()["device"]["self_test"],
            json({{"running", false}, {"latest", nullptr}}));
  ASSERT_EQ(daemon->post("/start", "{}").status, 201);
  const auto reply = daemon->post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  const json result = reply.json();
  std::printf("e2e self-test (sim, healthy): %s\n", result.dump().c_str());
  EXPECT_TRUE(result["pass"].get<bool>());
  EXPECT_TRUE(result["reasons"].empty());
  EXPECT_EQ(result["limits"]["low"], 243);
  EXPECT_EQ(result["limits"]["high"], 575);
  EXPECT_NEAR(result["positive_bias"]["x"].get<double>(), 452, 10);
  EXPECT_NEAR(result["negative_bias"]["z"].get<double>(), -421, 10);
  const std::string session = result["session_id"].get<std::string>();
  // Kept with the session, on disk and in /device.
  const fs::path file = daemon->state_dir() / "sessions" / session / "selftest.json";
  ASSERT_TRUE(wait_until([&] { return fs::exists(file); }, 10s)) << file;
  std::ifstream in(file);
  const json stored = json::parse(in);
  ASSERT_EQ(stored["self_tests"].size(), 1u);
  EXPECT_EQ(stored["self_tests"][0]["pass"], true);
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200);
  EXPECT_EQ(device.json()["self_tests"].size(), 1u);
  // /status names it, so a page learns of it without asking the bridge.
  EXPECT_EQ(daemon->status()["device"]["self_test"],
            json({{"running", false},
                  {"latest",
                   {{"at", result["at"]}, {"pass", true}, {"session_id", result["session_id"]}}}}));
}

// The session id POST /start gives at `when` with session counter `number` (SessionStore).
std::string session_id_at(std::time_t when, int number) {
  std::tm utc{};
  ::gmtime_r(&when, &utc);
  char text[32];
  std::strftime(text, sizeof text, "%Y%m%d-%H%M%S", &utc);
  return std::string(text) + "-" + std::to_string(number);
}

// A self-test of a session whose session.json cannot be written yet (a directory stands at its
// session.json.tmp, planted for every id the start can get) is answered, but its selftest.json
// waits: a crash then would leave a directory holding it and no session.json, which the loader
// skips. Once session.json is written, the self-test follows it.
TEST(DeviceApi, ASelfTestWaitsForItsSessionJsonAndIsWrittenAfterIt) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s));
  const fs::path sessions = daemon->state_dir() / "sessions";
  // The first session of an empty state dir is number 1; its id names the second it starts in.
  std::vector<fs::path> planted;
  const std::time_t now = std::time(nullptr);
  for (std::time_t when = now - 1; when <= now + 60; ++when) {
    planted.push_back(sessions / session_id_at(when, 1));
    fs::create_directories(planted.back() / "session.json.tmp");
  }
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  const fs::path session_dir = sessions / id;
  for (const fs::path& dir : planted)
    if (dir != session_dir) fs::remove_all(dir);
  ASSERT_TRUE(fs::exists(session_dir / "session.json.tmp")) << id << " was not planted";
  ASSERT_FALSE(fs::exists(session_dir / "session.json"));
  EXPECT_EQ(daemon->status()["storage"]["ok"], false) << daemon->status()["storage"].dump();

  const auto reply = daemon->post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_EQ(reply.json()["session_id"], id);
  EXPECT_FALSE(fs::exists(session_dir / "selftest.json"))
      << "selftest.json written into a directory without session.json";
  EXPECT_FALSE(fs::exists(session_dir / "session.json"));

  // The write goes through again: session.json first, then the self-test.
  fs::remove(session_dir / "session.json.tmp");
  const fs::path file = session_dir / "selftest.json";
  ASSERT_TRUE(wait_until([&] { return fs::exists(file); }, 10s)) << daemon->log_text();
  EXPECT_TRUE(fs::exists(session_dir / "session.json"));
  std::ifstream in(file);
  const json stored = json::parse(in);
  ASSERT_EQ(stored["self_tests"].size(), 1u) << stored.dump();
  EXPECT_EQ(stored["self_tests"][0], reply.json());
  // Logged once the file is in place, so looked for until it comes.
  const std::string saved =
      "saved the selftest of session " + id + ", written after its session.json";
  EXPECT_TRUE(wait_until([&] { return daemon->log_text().find(saved) != std::string::npos; }, 5s))
      << daemon->log_text();
  EXPECT_TRUE(wait_until([&] { return daemon->status()["storage"]["ok"] == true; }, 5s));
}

json read_json(const fs::path& file) {
  std::ifstream in(file);
  return json::parse(in, nullptr, false);
}

// Stops magcald with SIGTERM and starts it again on the same state dir.
void restart(DaemonProcess& daemon) {
  daemon.send_signal(SIGTERM);
  ASSERT_TRUE(daemon.wait_exit(30s)) << "still running 30 s after SIGTERM";
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
}

// A session's selftest.json is read back at start: /device shows it, and nothing written later
// loses its entries.
TEST(DeviceApi, SelfTestsOnDiskAreReadBackAfterARestartAndNeverOverwritten) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string first = started.json()["id"];
  const auto one = daemon->post("/selftest");
  const auto two = daemon->post("/selftest");
  ASSERT_EQ(one.status, 200) << one.body;
  ASSERT_EQ(two.status, 200) << two.body;
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const fs::path file = daemon->state_dir() / "sessions" / first / "selftest.json";
  ASSERT_TRUE(wait_until([&] { return read_json(file)["self_tests"].size() == 2; }, 10s));

  restart(*daemon);
  auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["self_tests"], json::array({one.json(), two.json()}));

  // Between sessions: pending, the stopped session's file as it was.
  const auto three = daemon->post("/selftest");
  ASSERT_EQ(three.status, 200) << three.body;
  EXPECT_TRUE(three.json()["session_id"].is_null()) << three.body;
  EXPECT_EQ(read_json(file)["self_tests"], json::array({one.json(), two.json()}));
  const auto next = daemon->post("/start", "{}");
  ASSERT_EQ(next.status, 201) << next.body;
  const std::string second = next.json()["id"];
  const json taken = read_json(daemon->state_dir() / "sessions" / second / "selftest.json");
  ASSERT_EQ(taken["self_tests"].size(), 1u) << taken.dump();
  EXPECT_EQ(taken["self_tests"][0]["at"], three.json()["at"]);
  EXPECT_EQ(read_json(file)["self_tests"].size(), 2u);
}

// A selftest.json that does not parse (cut short) is set aside at start with a log line naming
// it, listed in /status storage.set_aside as every file set aside is, never written over, and
// the session's self-tests start anew.
TEST(DeviceApi, ACutSelftestJsonIsSetAsideAtStartAndNotOverwritten) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  ASSERT_EQ(daemon->post("/selftest").status, 200);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const fs::path file = daemon->state_dir() / "sessions" / id / "selftest.json";
  ASSERT_TRUE(wait_until([&] { return read_json(file).is_object(); }, 10s));
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(30s));
  const std::string cut = R"({"self_tests": [{"chip": "hmc5883l", "at": "2026-)";
  std::ofstream(file, std::ios::trunc) << cut;

  daemon->start();
  ASSERT_TRUE(daemon->wait_healthy(30s)) << daemon->log_text();
  EXPECT_FALSE(fs::exists(file));
  std::vector<fs::path> aside;
  for (const auto& entry : fs::directory_iterator(file.parent_path()))
    if (entry.path().filename().string().rfind("selftest.json.corrupt-", 0) == 0)
      aside.push_back(entry.path());
  ASSERT_EQ(aside.size(), 1u) << daemon->log_text();
  EXPECT_EQ(read_text(aside[0]), cut);
  const std::string logged = file.string() + " is damaged; set aside as " + aside[0].string();
  EXPECT_NE(daemon->log_text().find(logged), std::string::npos) << daemon->log_text();
  const auto status = daemon->get("/status");
  ASSERT_EQ(status.status, 200) << status.body;
  EXPECT_EQ(status.json()["storage"]["set_aside"], json::array({aside[0].string()})) << status.body;
  EXPECT_EQ(status.json()["storage"]["ok"], true) << status.body;
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["self_tests"], json::array());
}

// Stops `daemon`, writes `text` as its pending_selftest.json, starts it again and checks that
// /status lists that one file as set aside, renamed, its bytes kept, and that the log says so
// (with `log_tail` after the new name); `aside` is the new name.
void restart_on_pending_selftests(DaemonProcess& daemon, const std::string& text,
                                  const std::string& log_tail, std::string& aside) {
  daemon.send_signal(SIGTERM);
  ASSERT_TRUE(daemon.wait_exit(30s));
  const fs::path pending = daemon.state_dir() / "pending_selftest.json";
  std::ofstream(pending, std::ios::trunc) << text;
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
  const auto status = daemon.get("/status");
  ASSERT_EQ(status.status, 200) << status.body;
  const json set_aside = status.json()["storage"]["set_aside"];
  ASSERT_EQ(set_aside.size(), 1u) << status.body;
  aside = set_aside[0];
  EXPECT_EQ(aside.rfind(pending.string() + ".corrupt-", 0), 0u) << aside;
  EXPECT_EQ(read_text(aside), text);
  EXPECT_NE(
      daemon.log_text().find(pending.string() + " is damaged; set aside as " + aside + log_tail),
      std::string::npos)
      << daemon.log_text();
}

// So is a damaged pending_selftest.json; the daemon runs on and keeps the next pending test.
TEST(DeviceApi, ADamagedPendingSelftestJsonIsSetAsideAndListedInStatus) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  std::string aside;
  ASSERT_NO_FATAL_FAILURE(
      restart_on_pending_selftests(*daemon, R"({"self_tests": "none"})", "", aside));
  const auto test = daemon->post("/selftest");
  ASSERT_EQ(test.status, 200) << test.body;
  EXPECT_EQ(read_json(daemon->state_dir() / "pending_selftest.json")["self_tests"],
            json::array({test.json()}));
}

// A pending_selftest.json that parses but holds an entry that is no self-test passes start-up's
// check; the device routes set it aside when they read it, and /status and /metrics list and
// count it as every file set aside, its bytes kept for a person.
TEST(DeviceApi, APendingSelftestJsonWithAnEntryThatIsNoSelfTestIsListedAndCountedWhenSetAside) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto test = daemon->post("/selftest");
  ASSERT_EQ(test.status, 200) << test.body;
  const std::string hostile =
      json{{"self_tests", json::array({test.json(), {{"x", 1}}})}}.dump(2) + "\n";
  std::string aside;
  ASSERT_NO_FATAL_FAILURE(
      restart_on_pending_selftests(*daemon, hostile, ", its other self-tests are loaded", aside));
  const fs::path pending = daemon->state_dir() / "pending_selftest.json";
  const auto metrics = daemon->get("/metrics");
  EXPECT_NE(metrics.body.find("\nmagcal_files_set_aside_total 1\n"), std::string::npos)
      << metrics.body;
  // The good entry is loaded (read back at start: not taken) and written anew without the other.
  const json kept = daemon->get("/device").json()["pending_self_tests"];
  ASSERT_EQ(kept.size(), 1u) << kept.dump();
  EXPECT_EQ(kept[0]["at"], test.json()["at"]);
  EXPECT_EQ(read_json(pending)["self_tests"].size(), 1u);
}

// A self-test run before the first session is the device's pending self-test: shown by
// /device, and taken by the next session started on the same bridge.
TEST(DeviceApi, ASelfTestBeforeAnySessionIsPendingUntilTheNextSessionTakesIt) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto reply = daemon->post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_TRUE(reply.json()["session_id"].is_null());
  EXPECT_FALSE(reply.json().contains("not_taken")) << reply.body;
  const fs::path pending = daemon->state_dir() / "pending_selftest.json";
  EXPECT_EQ(read_json(pending)["self_tests"], json::array({reply.json()}));
  auto device = daemon->get("/device");
  EXPECT_EQ(device.json()["pending_self_tests"], json::array({reply.json()})) << device.body;
  EXPECT_EQ(device.json()["self_tests"], json::array());

  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  json expected = reply.json();
  expected["session_id"] = id;
  const fs::path file = daemon->state_dir() / "sessions" / id / "selftest.json";
  EXPECT_EQ(read_json(file)["self_tests"], json::array({expected}));
  EXPECT_EQ(read_json(pending)["self_tests"], json::array());
  device = daemon->get("/device");
  EXPECT_EQ(device.json()["self_tests"], json::array({expected})) << device.body;
  EXPECT_EQ(device.json()["pending_self_tests"], json::array());
}

// magcald cannot know what was plugged in while it was down: a pending self-test read back at
// start is kept, marked not taken with why, and the next session does not take it.
TEST(DeviceApi, APendingSelfTestFromBeforeARestartIsKeptButNotTaken) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto reply = daemon->post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;

  restart(*daemon);
  auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  const json listed = device.json()["pending_self_tests"];
  ASSERT_EQ(listed.size(), 1u) << device.body;
  EXPECT_EQ(listed[0]["at"], reply.json()["at"]);
  EXPECT_EQ(listed[0]["not_taken"],
            "magcald restarted after it: the unit on the bridge may be another now");
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  EXPECT_FALSE(fs::exists(daemon->state_dir() / "sessions" / id / "selftest.json"));
  device = daemon->get("/device");
  EXPECT_EQ(device.json()["self_tests"], json::array()) << device.body;
  EXPECT_EQ(device.json()["pending_self_tests"], listed) << device.body;
  EXPECT_EQ(read_json(daemon->state_dir() / "pending_selftest.json")["self_tests"], listed);
}

// magcal-sim --pty behind `link`, as a USB adapter behind its by-id name: the process and the
// pty path it printed.
struct SimOnPty {
  pid_t pid = -1;
  std::string slave;
};

SimOnPty start_pty_sim(const fs::path& scratch, const fs::path& link,
                       std::vector<std::string> args) {
  fs::create_directories(scratch);
  std::vector<std::string> argv = {MAGCAL_SIM_PATH, "--pty", "--rate", "100"};
  argv.insert(argv.end(), args.begin(), args.end());
  SimOnPty sim;
  sim.pid = spawn(argv, scratch);
  wait_until(
      [&] {
        const std::string out = read_text(scratch / "stdout");
        if (out.find('\n') == std::string::npos) return false;
        sim.slave = out.substr(0, out.find('\n'));
        return true;
      },
      20s);
  if (sim.slave.empty()) throw std::runtime_error("magcal-sim printed no pty path");
  fs::remove(link);
  fs::create_symlink(sim.slave, link);
  return sim;
}

void stop_pty_sim(const SimOnPty& sim, const fs::path& scratch) {
  ::kill(sim.pid, SIGKILL);
  finish(sim.pid, scratch, 30s);
}

// A sensor swap at the bench: a good sensor self-tested, unplugged, and a sensor with a stuck axis
// plugged in behind the same adapter path. The session started then is of the stuck one: it
// must not hold the good one's pass, and /device says why the pending test was not taken.
TEST(DeviceApi, APendingSelfTestIsNotTakenByASessionAfterAnUnplugAndReplug) {
  TempDir dir;
  const fs::path link = dir.path() / "bridge";
  const SimOnPty good = start_pty_sim(dir.path() / "good", link, {});
  auto daemon = start_daemon({"--device", link.string(), "--format", "binary"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s)) << daemon->log_text();
  const auto passed = daemon->post("/selftest");
  ASSERT_EQ(passed.status, 200) << passed.body;
  ASSERT_EQ(passed.json()["pass"], true) << passed.body;

  stop_pty_sim(good, dir.path() / "good");
  ASSERT_TRUE(wait_until([&] { return !connected(*daemon); }, 20s)) << daemon->log_text();
  const SimOnPty stuck = start_pty_sim(dir.path() / "stuck", link, {"--stuck", "y"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s)) << daemon->log_text();
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];

  EXPECT_FALSE(fs::exists(daemon->state_dir() / "sessions" / id / "selftest.json"));
  auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["self_tests"], json::array()) << device.body;
  const json pending = device.json()["pending_self_tests"];
  ASSERT_EQ(pending.size(), 1u) << device.body;
  EXPECT_EQ(pending[0]["at"], passed.json()["at"]);
  EXPECT_EQ(pending[0]["not_taken"],
            "the device disconnected after it: the unit on the bridge may be another now");
  // The unit there now fails: its session records that, and only that.
  const auto failed = daemon->post("/selftest");
  ASSERT_EQ(failed.status, 200) << failed.body;
  EXPECT_EQ(failed.json()["pass"], false) << failed.body;
  EXPECT_EQ(failed.json()["session_id"], id);
  const json stored =
      read_json(daemon->state_dir() / "sessions" / id / "selftest.json")["self_tests"];
  EXPECT_EQ(stored, json::array({failed.json()}));
  stop_pty_sim(stuck, dir.path() / "stuck");
}

// A bridge played on a pty by a thread of the test, its sensor one the test can pull and plug
// back while the bridge stays connected: the simulator's readings and answers to commands, and
// while the sensor is out, the firmware's heartbeats in place of readings (protocol/FORMAT.md).
// It can also go silent, the port open: a hung microcontroller reads and sends nothing.
class BridgeWithPluggableSensor {
 public:
  // `silent`: it starts hung, as a board powered up after its USB-serial cable is plugged in.
  explicit BridgeWithPluggableSensor(bool silent = false)
      : hmc_(options(magcal::protocol::Chip::hmc5883l)),
        qmc_(options(magcal::protocol::Chip::qmc5883l)),
        silent_(silent),
        thread_([this] { run(); }) {}
  ~BridgeWithPluggableSensor() {
    running_ = false;
    thread_.join();
  }
  BridgeWithPluggableSensor(const BridgeWithPluggableSensor&) = delete;
  BridgeWithPluggableSensor& operator=(const BridgeWithPluggableSensor&) = delete;

  const std::string& slave_path() const { return pty_.slave_path(); }
  // The HMC5883L plugged back in, or pulled.
  void set_sensor(bool present) { sensor_ = present ? Sensor::hmc5883l : Sensor::none; }
  // A QMC5883L plugged in where the HMC5883L was, the bridge staying connected.
  void plug_qmc5883l() { sensor_ = Sensor::qmc5883l; }
  void set_silent(bool silent) { silent_ = silent; }

 private:
  enum class Sensor { none, hmc5883l, qmc5883l };
  static magcal::sim::SimOptions options(magcal::protocol::Chip chip) {
    magcal::sim::SimOptions o;
    o.format = magcal::protocol::Format::binary;
    o.chip = chip;
    o.rate_hz = magcal::sim::chip_defaults(chip).rate_hz;
    o.gain_code = magcal::sim::chip_defaults(chip).gain_code;
    return o;
  }
  // The firmware with no sensor: identify names none, every other command is NAKed.
  static void answer_without_sensor(const magcal::protocol::CommandFrame& frame,
                                    std::vector<std::uint8_t>& out) {
    const std::uint8_t payload[MAGCAL_IDENTIFY_PAYLOAD] = {1, 0, MAGCAL_CHIP_NONE, 0, 0, 0, 0,
                                                           0, 1};
    const bool identify = frame.command == MAGCAL_CMD_IDENTIFY;
    const std::size_t at = out.size();
    out.resize(at + MAGCAL_ACK_MAX_SIZE);
    out.resize(at + magcal_ack_encode(out.data() + at, frame.sequence, frame.command,
                                      identify ? MAGCAL_ACK_OK : MAGCAL_NAK_NO_SENSOR,
                                      identify ? payload : nullptr, identify ? sizeof payload : 0));
  }
  // Every 10 ms: answers the commands magcald wrote, then sends a reading or a heartbeat.
  void run() {
    magcal::protocol::CommandParser parser;
    std::uint16_t next_sequence = 0;  // a heartbeat carries the next reading's
    while (running_) {
      std::vector<std::uint8_t> out;
      struct pollfd ready {};
      ready.fd = pty_.master_fd();
      ready.events = POLLIN;
      if (silent_) {
        ::poll(nullptr, 0, 10);  // the bridge's own pace; what magcald writes waits in the pty
        continue;
      }
      if (::poll(&ready, 1, 10) == 1 && (ready.revents & POLLIN) != 0) {
        std::uint8_t buffer[256];
        const ssize_t n = ::read(pty_.master_fd(), buffer, sizeof buffer);
        std::vector<magcal::protocol::CommandFrame> frames;
        if (n > 0) parser.feed(buffer, static_cast<std::size_t>(n), frames);
        for (const auto& frame : frames) {
          if (auto* chip = sensor()) {
            chip->command(frame, out);
          } else {
            answer_without_sensor(frame, out);
          }
        }
      }
      if (auto* chip = sensor()) {
        next_sequence = static_cast<std::uint16_t>(chip->next_frame(out).sequence + 1);
      } else {
        const std::size_t at = out.size();
        out.resize(at + MAGCAL_FRAME_SIZE);
        magcal_heartbeat_encode(out.data() + at, next_sequence);
      }
      if (!write_while(pty_.master_fd(), out, running_)) return;
    }
  }

  magcal::sim::BridgeSimulator* sensor() {
    const Sensor now = sensor_;
    return now == Sensor::hmc5883l ? &hmc_ : now == Sensor::qmc5883l ? &qmc_ : nullptr;
  }

  PtyPair pty_;
  magcal::sim::BridgeSimulator hmc_, qmc_;
  std::atomic<Sensor> sensor_{Sensor::hmc5883l};
  std::atomic<bool> silent_;
  std::atomic<bool> running_{true};
  std::thread thread_;  // last: it uses the members above
};

// What /status says of the bridge's sensor ("unknown", "present", "none").
std::string sensor_state(const DaemonProcess& daemon) {
  const json status = daemon.status();
  return status.is_object() ? status["device"].value("sensor", std::string()) : std::string();
}

// A sensor pulled from a live bridge and one plugged in: the connection never ended, but the
// unit may be another, so the session started then does not take the self-test of the one
// before, and /device says why.
TEST(DeviceApi, APendingSelfTestIsNotTakenByASessionAfterTheBridgeLostItsSensor) {
  BridgeWithPluggableSensor bridge;
  auto daemon = start_daemon({"--device", bridge.slave_path(), "--format", "binary"});
  ASSERT_TRUE(
      wait_until([&] { return bridge_known(*daemon) && sensor_state(*daemon) == "present"; }, 20s))
      << daemon->log_text();
  const auto passed = daemon->post("/selftest");
  ASSERT_EQ(passed.status, 200) << passed.body;
  ASSERT_FALSE(passed.json().contains("not_taken")) << passed.body;

  bridge.set_sensor(false);
  ASSERT_TRUE(wait_until([&] { return sensor_state(*daemon) == "none"; }, 20s))
      << daemon->log_text();
  bridge.set_sensor(true);
  ASSERT_TRUE(wait_until([&] { return sensor_state(*daemon) == "present"; }, 20s))
      << daemon->log_text();
  const json device_status = daemon->status()["device"];
  EXPECT_EQ(device_status["connected"], true);
  EXPECT_EQ(device_status["reconnects"], 0) << "the loss must be the sensor's, not the port's";

  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  EXPECT_FALSE(fs::exists(daemon->state_dir() / "sessions" / id / "selftest.json"));
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["self_tests"], json::array()) << device.body;
  json expected = passed.json();
  expected["not_taken"] =
      "the bridge lost its sensor after it: the unit on the bridge may be another now";
  EXPECT_EQ(device.json()["pending_self_tests"], json::array({expected})) << device.body;
  EXPECT_EQ(read_json(daemon->state_dir() / "pending_selftest.json")["self_tests"],
            json::array({expected}));
}

// A bridge that stays open but sends nothing (hung, reset-looping, its sensor perhaps swapped
// meanwhile) is neither a disconnect nor a lost sensor, yet the unit may be another after it: a
// session started after the silence, or during it, does not take the self-test made before.
TEST(DeviceApi, APendingSelfTestIsNotTakenByASessionAfterTheBridgeWentSilent) {
  const std::string why =
      "the bridge went silent after it (nothing for over 1000 ms): the unit on the bridge may be "
      "another now";
  const auto judge = [&](bool started_while_silent) {
    BridgeWithPluggableSensor bridge;
    // stale once no sample came for 2 s: longer than the 1000 ms that make a silence.
    auto daemon =
        start_daemon({"--device", bridge.slave_path(), "--format", "binary", "--stale-after", "2"});
    const auto stale = [&] { return daemon->status()["device"]["stale"] == true; };
    ASSERT_TRUE(wait_until(
        [&] { return bridge_known(*daemon) && sensor_state(*daemon) == "present"; }, 20s))
        << daemon->log_text();
    const auto passed = daemon->post("/selftest");
    ASSERT_EQ(passed.status, 200) << passed.body;
    ASSERT_FALSE(passed.json().contains("not_taken")) << passed.body;
    const fs::path pending = daemon->state_dir() / "pending_selftest.json";
    json expected = passed.json();
    expected["not_taken"] = why;

    bridge.set_silent(true);
    ASSERT_TRUE(wait_until(stale, 20s)) << daemon->log_text();
    std::string id;
    if (started_while_silent) {
      const auto started = daemon->post("/start", "{}");
      ASSERT_EQ(started.status, 201) << started.body;
      id = started.json()["id"];
      // Judged at the start, before the silence ended: /device waits for the bridge, the file not.
      EXPECT_EQ(read_json(pending)["self_tests"], json::array({expected}));
    }
    bridge.set_silent(false);
    ASSERT_TRUE(wait_until([&] { return !stale(); }, 20s)) << daemon->log_text();
    const json status = daemon->status();
    EXPECT_EQ(status["device"]["connected"], true);
    EXPECT_EQ(status["device"]["reconnects"], 0)
        << "the silence must be the bridge's, not the port's";
    EXPECT_EQ(status["device"]["sensor"], "present");
    EXPECT_EQ(status["counters"]["heartbeats"], 0) << "no sensor was lost";
    EXPECT_NE(daemon->log_text().find(": the bridge sent nothing for over 1000 ms, connected all "
                                      "along"),
              std::string::npos)
        << daemon->log_text();
    if (!started_while_silent) {
      const auto started = daemon->post("/start", "{}");
      ASSERT_EQ(started.status, 201) << started.body;
      id = started.json()["id"];
    }
    EXPECT_FALSE(fs::exists(daemon->state_dir() / "sessions" / id / "selftest.json"));
    const auto device = daemon->get("/device");
    ASSERT_EQ(device.status, 200) << device.body;
    EXPECT_EQ(device.json()["self_tests"], json::array()) << device.body;
    EXPECT_EQ(device.json()["pending_self_tests"], json::array({expected})) << device.body;
    EXPECT_EQ(read_json(pending)["self_tests"], json::array({expected}));
  };
  for (const bool started_while_silent : {false, true}) {
    SCOPED_TRACE(started_while_silent ? "started while silent" : "started after the silence");
    judge(started_while_silent);
  }
}

// A board powered up after its USB-serial cable: the port opens on a bridge that hears and sends
// nothing while the connect's identifies go out. It is no bridge without commands: asked again at
// its first frame, it answers, and /device and the self-test work without a replug.
TEST(DeviceApi, ABridgeSilentThroughTheConnectsIdentifiesIsAskedAgainAtItsFirstFrame) {
  BridgeWithPluggableSensor bridge(/*silent=*/true);
  auto daemon = start_daemon({"--device", bridge.slave_path(), "--format", "binary"});
  const auto commands_unavailable = [&] {
    return daemon->status()["device"]["commands_unavailable"];
  };
  // The end of the connect's series: the log says it, or (the wrong way) /status gives up.
  ASSERT_TRUE(wait_until(
      [&] {
        return daemon->log_text().find(
                   "identify unanswered 5 times while the bridge sent "
                   "nothing") != std::string::npos ||
               !commands_unavailable().is_null();
      },
      20s))
      << daemon->log_text();
  EXPECT_TRUE(commands_unavailable().is_null()) << daemon->status().dump();
  EXPECT_FALSE(bridge_known(*daemon));

  bridge.set_silent(false);
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s)) << daemon->log_text();
  EXPECT_TRUE(commands_unavailable().is_null()) << daemon->status().dump();
  EXPECT_EQ(daemon->status()["device"]["reconnects"], 0);
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["chip"], "hmc5883l") << device.body;
  const auto tested = daemon->post("/selftest");
  EXPECT_EQ(tested.status, 200) << tested.body;
}

// What /status says of the bridge: device.chip and device.bridge's chip, range and LSB/G.
std::string bridge_in_status(const DaemonProcess& daemon) {
  const json device = daemon.status()["device"];
  const json& bridge = device["bridge"];
  std::string text = device.value("chip", std::string("?")) + " | ";
  if (!bridge.is_object()) return text + "no bridge";
  text += bridge.value("chip", std::string("?"));
  for (const char* key : {"range", "lsb_per_gauss"})
    text += " " + (bridge.contains(key) ? bridge[key].dump() : std::string("-"));
  return text;
}

// Waits until /status names the bridge's HMC5883L at its default range; says what it holds
// instead when it does not.
testing::AssertionResult bridge_has_hmc5883l(DaemonProcess& daemon) {
  const auto named = [&] { return bridge_in_status(daemon) == "hmc5883l | hmc5883l 1 1090.0"; };
  if (wait_until(named, 20s)) return testing::AssertionSuccess();
  return testing::AssertionFailure() << bridge_in_status(daemon) << "\n" << daemon.log_text();
}

// An HMC5883L pulled from a live bridge and a QMC5883L plugged in, USB connected all along: the
// identify answer of the HMC5883L goes with its sensor, /status names the QMC5883L at its own
// range with no GET /device asked, and the log calls it a chip change, not a gain change.
TEST(DeviceApi, ASensorSwappedOnALiveBridgeIsNamedInStatusWithItsOwnRange) {
  BridgeWithPluggableSensor bridge;
  auto daemon = start_daemon({"--device", bridge.slave_path(), "--format", "binary"});
  ASSERT_TRUE(bridge_has_hmc5883l(*daemon));

  bridge.set_sensor(false);
  ASSERT_TRUE(wait_until([&] { return sensor_state(*daemon) == "none"; }, 20s))
      << daemon->log_text();
  // The bridge asked again says it has none; the samples were the HMC5883L's.
  EXPECT_TRUE(wait_until([&] { return bridge_in_status(*daemon) == "hmc5883l | none 0 -"; }, 20s))
      << bridge_in_status(*daemon);

  bridge.plug_qmc5883l();
  EXPECT_TRUE(
      wait_until([&] { return bridge_in_status(*daemon) == "qmc5883l | qmc5883l 0 12000.0"; }, 20s))
      << bridge_in_status(*daemon) << "\n"
      << daemon->log_text();
  const json status = daemon->status();
  EXPECT_EQ(status["device"]["reconnects"], 0) << "the swap must be the sensor's, not the port's";
  const std::string log = daemon->log_text();
  EXPECT_NE(log.find(": the frames' chip changed: hmc5883l -> qmc5883l at gain code 0"),
            std::string::npos)
      << log;
  EXPECT_EQ(log.find("gain code 1 -> 0"), std::string::npos) << log;
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["gain_changes"], json::array()) << device.body;
}

// How many times `text` holds `part`.
std::size_t occurrences(const std::string& text, const std::string& part) {
  std::size_t count = 0;
  for (auto at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++count;
  return count;
}

// The gain changes /device lists are the sensor's: an HMC5883L's range change, then the sensor
// swapped for a QMC5883L on the live bridge, leaves none of the HMC5883L's in the list, and the
// QMC5883L's own change is listed alone. The log says the gain of the first frame once.
TEST(DeviceApi, ASensorSwappedOnALiveBridgeStartsTheGainChangesAnew) {
  BridgeWithPluggableSensor bridge;
  auto daemon = start_daemon({"--device", bridge.slave_path(), "--format", "binary"});
  ASSERT_TRUE(bridge_has_hmc5883l(*daemon));
  const auto gain_changes = [&] {
    const auto device = daemon->get("/device");
    return device.status == 200 ? device.json()["gain_changes"] : json(device.body);
  };
  ASSERT_EQ(daemon->post("/device/config", R"({"range": 5})").status, 200);
  ASSERT_TRUE(wait_until([&] { return gain_changes().size() == 1; }, 20s)) << gain_changes();
  EXPECT_EQ(gain_changes()[0]["from"], 1);
  EXPECT_EQ(gain_changes()[0]["to"], 5);

  bridge.plug_qmc5883l();
  ASSERT_TRUE(
      wait_until([&] { return bridge_in_status(*daemon) == "qmc5883l | qmc5883l 0 12000.0"; }, 20s))
      << bridge_in_status(*daemon) << "\n"
      << daemon->log_text();
  EXPECT_EQ(gain_changes(), json::array()) << "the HMC5883L's change is not the QMC5883L's";
  ASSERT_EQ(daemon->post("/device/config", R"({"range": 1})").status, 200);
  ASSERT_TRUE(wait_until([&] { return gain_changes().size() == 1; }, 20s)) << gain_changes();
  EXPECT_EQ(gain_changes()[0]["from"], 0);
  EXPECT_EQ(gain_changes()[0]["to"], 1);

  const std::string log = daemon->log_text();
  const std::string first_gain = "device " + bridge.slave_path() + ": frames at gain code ";
  EXPECT_EQ(occurrences(log, first_gain), 1u) << log;
  EXPECT_NE(log.find(first_gain + "1 (hmc5883l, ±1.3 Ga)\n"), std::string::npos) << log;
  EXPECT_NE(log.find(": the frames' chip changed: hmc5883l -> qmc5883l at gain code 0"),
            std::string::npos)
      << log;
}

// Only the newest kMaxPendingSelfTests (10) pending self-tests are kept: the file is rewritten
// and fsynced per test, and a session takes no more than those.
TEST(DeviceApi, OnlyTheNewestTenPendingSelfTestsAreKept) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  std::vector<json> replies;
  for (int i = 0; i < 13; ++i) {
    const auto reply = daemon->post("/selftest");
    ASSERT_EQ(reply.status, 200) << reply.body;
    replies.push_back(reply.json());
  }
  const json newest = std::vector<json>(replies.end() - 10, replies.end());
  EXPECT_EQ(read_json(daemon->state_dir() / "pending_selftest.json")["self_tests"], newest);
  EXPECT_EQ(daemon->get("/device").json()["pending_self_tests"], newest);
  EXPECT_NE(daemon->log_text().find("1 older pending self-test dropped: the newest 10 are kept"),
            std::string::npos)
      << daemon->log_text();
  const auto started = daemon->post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  const json taken =
      read_json(daemon->state_dir() / "sessions" / id / "selftest.json")["self_tests"];
  ASSERT_EQ(taken.size(), 10u) << taken.dump();
  EXPECT_EQ(taken[0]["at"], newest[0]["at"]);
}

// A session whose directory cannot be made yet (sessions/ unwritable for the daemon, which
// runs as nobody) takes the pending self-test, but it stays in pending_selftest.json until
// the session's selftest.json is on disk: killed meanwhile, the test is still there once.
TEST(DeviceApi, APendingSelfTestTakenBeforeItsSessionIsOnDiskSurvivesAKill) {
  TempDir dir;
  const fs::path state = nobody_state_dir(dir);
  DaemonProcess daemon(nobody_on_sim(state));
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
  const auto reply = daemon.post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  const fs::path pending = state / "pending_selftest.json";
  ASSERT_EQ(read_json(pending)["self_tests"].size(), 1u);

  fs::create_directories(state / "sessions");
  fs::permissions(state / "sessions", fs::perms(0555));
  const auto started = daemon.post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  EXPECT_EQ(daemon.status()["storage"]["ok"], false) << daemon.status().dump();
  json taken = reply.json();
  taken["session_id"] = id;
  EXPECT_EQ(read_json(pending)["self_tests"], json::array({taken}));
  EXPECT_EQ(daemon.get("/device").json()["self_tests"], json::array({taken}));

  daemon.send_signal(SIGKILL);
  ASSERT_TRUE(daemon.wait_exit(30s));
  fs::permissions(state / "sessions", fs::perms(0755));
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
  const json listed = daemon.get("/device").json()["pending_self_tests"];
  ASSERT_EQ(listed.size(), 1u) << listed.dump();
  EXPECT_EQ(listed[0]["at"], reply.json()["at"]);
  EXPECT_TRUE(listed[0]["session_id"].is_null()) << listed.dump();
  EXPECT_EQ(listed[0]["not_taken"], "magcald stopped before session " + id +
                                        "'s selftest.json held it, and the unit on the bridge "
                                        "may be another now");
  EXPECT_EQ(read_json(pending)["self_tests"], listed);
}

// The same, without the kill: once the disk takes the session, its selftest.json holds the
// test and the pending file no longer does, so it is kept exactly once.
TEST(DeviceApi, APendingSelfTestLeavesThePendingFileOnceItsSessionsFileIsOnDisk) {
  TempDir dir;
  const fs::path state = nobody_state_dir(dir);
  DaemonProcess daemon(nobody_on_sim(state));
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
  const auto reply = daemon.post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  fs::create_directories(state / "sessions");
  fs::permissions(state / "sessions", fs::perms(0555));
  const auto started = daemon.post("/start", "{}");
  ASSERT_EQ(started.status, 201) << started.body;
  const std::string id = started.json()["id"];
  const fs::path pending = state / "pending_selftest.json";
  EXPECT_EQ(read_json(pending)["self_tests"].size(), 1u);

  fs::permissions(state / "sessions", fs::perms(0755));
  const fs::path file = state / "sessions" / id / "selftest.json";
  ASSERT_TRUE(wait_until([&] { return read_json(pending)["self_tests"].empty(); }, 20s))
      << daemon.log_text();
  json taken = reply.json();
  taken["session_id"] = id;
  EXPECT_EQ(read_json(file)["self_tests"], json::array({taken}));
}

// Unit A's session stopped, the operator tests unit B's sensor, then starts B's session: the
// test is B's, not A's. One of another bridge (the device changed) waits for that bridge.
TEST(DeviceApi, ASelfTestBetweenSessionsIsTheNextSessionsNotThePreviousOnes) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  const auto a = daemon->post("/start", R"({"label": "unit A"})");
  ASSERT_EQ(a.status, 201) << a.body;
  const auto during = daemon->post("/selftest");
  ASSERT_EQ(during.status, 200) << during.body;
  EXPECT_EQ(during.json()["session_id"], a.json()["id"]);
  ASSERT_EQ(daemon->post("/stop").status, 200);
  const auto between = daemon->post("/selftest");
  ASSERT_EQ(between.status, 200) << between.body;
  EXPECT_TRUE(between.json()["session_id"].is_null()) << between.body;
  const fs::path sessions = daemon->state_dir() / "sessions";
  const std::string a_id = a.json()["id"];
  EXPECT_EQ(read_json(sessions / a_id / "selftest.json")["self_tests"],
            json::array({during.json()}));

  const auto b = daemon->post("/start", R"({"label": "unit B"})");
  ASSERT_EQ(b.status, 201) << b.body;
  const std::string b_id = b.json()["id"];
  const json b_tests = read_json(sessions / b_id / "selftest.json")["self_tests"];
  ASSERT_EQ(b_tests.size(), 1u) << b_tests.dump();
  EXPECT_EQ(b_tests[0]["at"], between.json()["at"]);
  EXPECT_EQ(b_tests[0]["session_id"], b_id);
  EXPECT_EQ(read_json(sessions / a_id / "selftest.json")["self_tests"].size(), 1u);
  ASSERT_EQ(daemon->post("/stop").status, 200);

  // Another device (a simulator of another spec is another bridge path): its session leaves
  // the first device's pending test alone.
  ASSERT_EQ(daemon->post("/selftest").status, 200);
  daemon->send_signal(SIGTERM);
  ASSERT_TRUE(daemon->wait_exit(30s));
  DaemonConfig config;
  config.args = {"--device", "sim:rate=160"};
  config.state_dir = daemon->state_dir();
  DaemonProcess other(config);
  other.start();
  ASSERT_TRUE(other.wait_healthy(30s)) << other.log_text();
  const auto c = other.post("/start", "{}");
  ASSERT_EQ(c.status, 201) << c.body;
  EXPECT_FALSE(fs::exists(sessions / c.json()["id"].get<std::string>() / "selftest.json"));
  EXPECT_EQ(read_json(daemon->state_dir() / "pending_selftest.json")["self_tests"].size(), 1u);
}

// A self-test as POST /selftest writes it, for files planted by a test.
json planted_self_test(const std::string& at) {
  return {{"chip", "hmc5883l"},
          {"at", at},
          {"session_id", nullptr},
          {"bridge", nullptr},
          {"gain_code", 5},
          {"positive_bias", {{"x", 450}, {"y", 451}, {"z", 420}}},
          {"negative_bias", {{"x", -450}, {"y", -451}, {"z", -420}}},
          {"pass", true},
          {"reasons", json::array()}};
}

// A pending_selftest.json magcald cannot read (root's, mode 0600, under a daemon running as
// nobody) is not written over: new self-tests wait in memory, /status lists the file in
// storage.unreadable, and once the file can be read they are appended to what it holds.
TEST(DeviceApi, AnUnreadablePendingSelftestJsonIsNotWrittenOverAndLosesNoEntry) {
  TempDir dir;
  const fs::path state = nobody_state_dir(dir);
  const fs::path pending = state / "pending_selftest.json";
  const std::string kept = json{{"self_tests", {planted_self_test("2026-01-02T03:04:05Z")}}}.dump();
  std::ofstream(pending) << kept;
  fs::permissions(pending, fs::perms(0600));
  DaemonProcess daemon(nobody_on_sim(state));
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
  const std::string why = "cannot read " + pending.string() + ": Permission denied";
  EXPECT_EQ(daemon.status()["storage"]["unreadable"], json::array({why})) << daemon.status().dump();

  const auto first = daemon.post("/selftest");
  ASSERT_EQ(first.status, 200) << first.body;
  EXPECT_TRUE(first.json()["session_id"].is_null());
  EXPECT_EQ(read_text(pending), kept);
  EXPECT_NE(daemon.log_text().find(why), std::string::npos) << daemon.log_text();
  EXPECT_EQ(daemon.status()["storage"]["unreadable"], json::array({why}));

  fs::permissions(pending, fs::perms(0644));
  const auto second = daemon.post("/selftest");
  ASSERT_EQ(second.status, 200) << second.body;
  const json stored = read_json(pending)["self_tests"];
  ASSERT_EQ(stored.size(), 3u) << stored.dump();
  EXPECT_EQ(stored[0]["at"], "2026-01-02T03:04:05Z");
  EXPECT_EQ(stored[1], first.json());
  EXPECT_EQ(stored[2], second.json());
  EXPECT_EQ(daemon.get("/device").json()["pending_self_tests"], stored);
  EXPECT_EQ(daemon.status()["storage"]["unreadable"], json::array());
}

// An entry of a self-tests file that is no self-test ({"x": 1}, a time that is none, a pass
// that is a string) is skipped with a warning naming it, and the file is set aside as a
// damaged one, its content kept; the entries that are self-tests load.
TEST(DeviceApi, AnEntryOfASelftestFileThatIsNoSelfTestIsSkippedAndTheFileSetAside) {
  TempDir dir;
  const fs::path state = dir.path() / "state";
  fs::create_directory(state);
  json bad_time = planted_self_test("yesterday");
  json bad_pass = planted_self_test("2026-01-02T03:04:06Z");
  bad_pass["pass"] = "yes";
  // Both forms of `at` load: whole seconds (files from before the milliseconds) and these.
  const std::string content =
      json{{"self_tests",
            {json{{"x", 1}}, planted_self_test("2026-01-02T03:04:05Z"), bad_time, bad_pass,
             planted_self_test("2026-01-02T03:04:06.250Z")}}}
          .dump();
  const fs::path pending = state / "pending_selftest.json";
  std::ofstream(pending) << content;
  DaemonConfig config;
  config.args = {"--device", "sim:rate=75"};
  config.state_dir = state;
  DaemonProcess daemon(config);
  daemon.start();
  ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();

  const json listed = daemon.get("/device").json()["pending_self_tests"];
  ASSERT_EQ(listed.size(), 2u) << listed.dump();
  EXPECT_EQ(listed[0]["at"], "2026-01-02T03:04:05Z");
  EXPECT_EQ(listed[1]["at"], "2026-01-02T03:04:06.250Z");
  const std::string log = daemon.log_text();
  for (const char* line : {": self-test 1 of 5 skipped: no 'chip'",
                           ": self-test 3 of 5 skipped: 'at' is not a UTC time",
                           ": self-test 4 of 5 skipped: 'pass' is not true or false"})
    EXPECT_NE(log.find(pending.string() + line), std::string::npos) << line << "\n" << log;
  std::vector<fs::path> aside;
  for (const auto& entry : fs::directory_iterator(state))
    if (entry.path().filename().string().rfind("pending_selftest.json.corrupt-", 0) == 0)
      aside.push_back(entry.path());
  ASSERT_EQ(aside.size(), 1u) << log;
  EXPECT_EQ(read_text(aside[0]), content);
  EXPECT_EQ(read_json(pending)["self_tests"], listed);
}

// /device/config's values are the command's argument byte: a whole number in any JSON
// spelling, and each refusal says what is wrong with it.
TEST(DeviceApi, DeviceConfigTakesWholeNumbersInAnySpellingAndSaysWhatIsWrong) {
  auto daemon = start_daemon({"--device", "sim:rate=75"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s));
  auto reply = daemon->post("/device/config", R"({"rate_hz": 160.0})");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_EQ(reply.json()["rate_hz"], 160);
  reply = daemon->post("/device/config", R"({"rate_hz": 7.5e1, "range": 5.0})");
  ASSERT_EQ(reply.status, 200) << reply.body;
  EXPECT_EQ(reply.json()["rate_hz"], 75);
  EXPECT_EQ(reply.json()["range"], 5);
  const auto message = [&](const std::string& body) {
    const auto refused = daemon->post("/device/config", body);
    EXPECT_EQ(refused.status, 400) << body << ": " << refused.body;
    return refused.json()["error"]["message"].get<std::string>();
  };
  // Whole, but a rate the chip lacks: said with the chip's rates.
  EXPECT_EQ(message(R"({"rate_hz": 1e2})"),
            "the hmc5883l has no rate of 100 Hz (" +
                magcal::protocol::supported_rates_text(magcal::protocol::Chip::hmc5883l) + ")");
  EXPECT_EQ(message(R"({"range": 300})"), "range 300 is out of range 0..255 (one byte)");
  EXPECT_EQ(message(R"({"range": -1})"), "range -1 is out of range 0..255 (one byte)");
  EXPECT_EQ(message(R"({"range": 9})"),
            "the hmc5883l has no range code 9 (" +
                magcal::protocol::supported_gain_codes_text(magcal::protocol::Chip::hmc5883l) +
                ")");
  EXPECT_EQ(message(R"({"rate_hz": 7.5})"), "rate_hz must be a whole number, not 7.5");
  EXPECT_EQ(message(R"({"rate_hz": "fast"})"), R"(rate_hz must be a number, not "fast")");
  EXPECT_EQ(message(R"({"rate": 75})"), "unknown field 'rate'");
  EXPECT_EQ(message("{}"), "give rate_hz, range or both");
  // Valid JSON whose number no double holds: said so, not called invalid JSON.
  EXPECT_EQ(message(R"({"rate_hz": 1e400})"),
            "request body holds the number 1e400, out of range (a double holds at most 1.8e308)");
  EXPECT_EQ(message(R"({"rate_hz": -2E+999})"),
            "request body holds the number -2E+999, out of range (a double holds at most 1.8e308)");
  EXPECT_EQ(message(R"({"rate_hz": 1e4)"), "request body is not valid JSON");
}

TEST(DeviceApi, SelfTestFailsWithTheReasonOnAStuckAxis) {
  auto daemon = start_daemon({"--device", "sim:rate=75,stuck=y"});
  const auto reply = daemon->post("/selftest");
  ASSERT_EQ(reply.status, 200) << reply.body;
  const json result = reply.json();
  std::printf("e2e self-test (sim, y stuck): %s\n", result.dump().c_str());
  EXPECT_FALSE(result["pass"].get<bool>());
  ASSERT_EQ(result["reasons"].size(), 2u);
  EXPECT_EQ(result["reasons"][0], "y positive bias 17 counts outside 243..575");
}

TEST(DeviceApi, Qmc5883lSelfTestIsNotSupported) {
  auto daemon = start_daemon({"--device", "sim:rate=50,chip=qmc5883l,gain=0"});
  const auto reply = daemon->post("/selftest");
  EXPECT_EQ(reply.status, 501) << reply.body;
  EXPECT_EQ(reply.json()["error"]["code"], "NOT_SUPPORTED");
  // Its own values: control register 1's four ODRs and two RNG codes (datasheet: 2 G, 8 G).
  const auto device = daemon->get("/device");
  ASSERT_EQ(device.status, 200) << device.body;
  EXPECT_EQ(device.json()["supported"]["rates_hz"], json::parse("[10, 50, 100, 200]"));
  EXPECT_EQ(device.json()["supported"]["ranges"],
            json::parse(R"([{"range": 0, "range_ga": 2.0}, {"range": 1, "range_ga": 8.0}])"));
}

// A simulated QMC5883L, chosen by the spec or by --chip: /status names one chip, and what
// GET /device reports is among what it says the chip supports (the bridge's QMC defaults).
TEST(DeviceApi, ASimulatedQmc5883lReportsOneChipAndARateItSupports) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"--device", "sim:chip=qmc5883l"},
        std::vector<std::string>{"--device", "sim", "--chip", "qmc5883l"}}) {
    SCOPED_TRACE(args[1] + (args.size() > 2 ? " " + args[3] : ""));
    auto daemon = start_daemon(args);
    ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s));
    const json status = daemon->status()["device"];
    EXPECT_EQ(status["chip"], "qmc5883l") << status.dump();
    EXPECT_EQ(status["bridge"]["chip"], "qmc5883l") << status.dump();
    const auto reply = daemon->get("/device");
    ASSERT_EQ(reply.status, 200) << reply.body;
    const json device = reply.json();
    EXPECT_EQ(device["chip"], "qmc5883l");
    EXPECT_EQ(device["rate_hz"], 50);
    EXPECT_EQ(device["range"], 0);
    EXPECT_EQ(device["range_ga"], 2.0);
    const json& rates = device["supported"]["rates_hz"];
    EXPECT_TRUE(std::find(rates.begin(), rates.end(), device["rate_hz"]) != rates.end())
        << device.dump();
    bool range_listed = false;
    for (const json& range : device["supported"]["ranges"])
      range_listed |= range["range"] == device["range"];
    EXPECT_TRUE(range_listed) << device.dump();
  }
}

// Tests pace the simulator at rates no chip has (sim:rate=500). /device says so, with the rate
// the frames really come at, beside the chip's own `supported`; once set to a chip rate, the
// flag is gone.
TEST(DeviceApi, ASimulatorRateTheChipLacksIsFlaggedAsSimulatedBesideTheChipsRates) {
  auto daemon = start_daemon({"--device", "sim:rate=500"});
  ASSERT_TRUE(wait_until([&] { return bridge_known(*daemon); }, 20s));
  auto reply = daemon->get("/device");
  ASSERT_EQ(reply.status, 200) << reply.body;
  json device = reply.json();
  EXPECT_EQ(device["rate_hz"], 500) << device.dump();
  EXPECT_EQ(device["simulated_rate"], true) << device.dump();
  EXPECT_EQ(device["supported"]["rates_hz"], json::parse("[15, 30, 75, 160]"));
  EXPECT_EQ(daemon->status()["device"]["bridge"]["simulated_rate"], true);  // the same view

  ASSERT_EQ(daemon->post("/device/config", R"({"rate_hz": 160})").status, 200);
  reply = daemon->get("/device");
  ASSERT_EQ(reply.status, 200) << reply.body;
  device = reply.json();
  EXPECT_EQ(device["rate_hz"], 160) << device.dump();
  EXPECT_FALSE(device.contains("simulated_rate")) << device.dump();
}

// A sketch printing ascii lines (the simulator in format ascii, magcald detecting it): the
// connect-time identify goes unanswered, so /status shows no bridge, says why, and counts no
// bad line, and /device gives the same reason in its 501.
TEST(DeviceApi, AnAsciiDeviceHasNoBridgeInStatusAndNoBadLinesFromTheProbe) {
  auto daemon = start_daemon({"--device", "sim:format=ascii,rate=160"});
  ASSERT_TRUE(wait_until(
      [&] {
        const json s = daemon->status();
        return s["device"]["format"] == "ascii" && s["counters"]["frames_ok"].get<int>() >= 50;
      },
      20s));
  const json status = daemon->status();
  EXPECT_EQ(status["counters"]["bad_lines"], 0) << status.dump();
  EXPECT_TRUE(status["device"]["bridge"].is_null()) << status.dump();
  ASSERT_TRUE(status["device"]["commands_unavailable"].is_string()) << status.dump();
  const auto reply = daemon->get("/device");
  EXPECT_EQ(reply.status, 501) << reply.body;
  EXPECT_EQ(reply.json()["error"]["message"], status["device"]["commands_unavailable"]);
}

TEST(DeviceApi, ABridgeThatDoesNotAnswerTheSelfTestGives504AndAGainChangeIsRecorded) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "binary"});
  PlayedBridge bridge;
  ASSERT_TRUE(serve_until_known(pty, *daemon, bridge));
  ASSERT_EQ(daemon->post("/start", "{}").status, 201);
  // 10 readings at gain 1 (1090 LSB/G), then 10 of the same field at gain 5 (390 LSB/G).
  for (int i = 0; i < 10; ++i) bridge.frame(pty, 1, 1090, 0, -545);
  for (int i = 0; i < 10; ++i) bridge.frame(pty, 5, 390, 0, -195);
  ASSERT_TRUE(wait_until(
      [&] {
        const json s = daemon->status()["session"];
        return s.is_object() && s["samples"].get<std::uint64_t>() == 20;
      },
      20s));
  // Every sample in uT by its own frame's gain: 100 uT on x, -50 on z, the same field.
  const auto samples = daemon->get("/samples");
  std::istringstream lines(samples.body);
  std::string line;
  std::getline(lines, line);
  EXPECT_EQ(line, "# chip: hmc5883l");
  std::getline(lines, line);
  EXPECT_EQ(line, "x_uT,y_uT,z_uT");
  int rows = 0;
  while (std::getline(lines, line)) {
    double x = 0, y = 0, z = 0;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf", &x, &y, &z), 3) << line;
    EXPECT_NEAR(x, 100, 1e-6) << line;
    EXPECT_NEAR(z, -50, 1e-6) << line;
    ++rows;
  }
  EXPECT_EQ(rows, 20);

  // The self-test goes unanswered: 504 after the command timeout, and the server stays usable.
  const auto started = std::chrono::steady_clock::now();
  const auto reply = daemon->post("/selftest");
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  EXPECT_EQ(reply.status, 504) << reply.body;
  EXPECT_EQ(reply.json()["error"]["code"], "BRIDGE_TIMEOUT");
  EXPECT_GE(waited_s, 1.9);
  // /device identifies again, answered by the bridge from its own thread, and lists the gain
  // change.
  std::atomic<bool> serving{true};
  std::thread answering([&] {
    while (serving) bridge.serve(pty, 5, 10);
  });
  const auto r = daemon->get("/device");
  serving = false;
  answering.join();
  ASSERT_EQ(r.status, 200) << r.body;
  const json device = r.json();
  ASSERT_EQ(device["gain_changes"].size(), 1u) << device.dump();
  EXPECT_EQ(device["gain_changes"][0]["from"], 1);
  EXPECT_EQ(device["gain_changes"][0]["to"], 5);
  EXPECT_EQ(device["gain_changes"][0]["session_samples"], 10);
}

// The firmware's receive buffer holds MAGCAL_BRIDGE_RX_BUFFER - 1 bytes and drops what comes
// beyond while the sketch is busy. A bridge played here answers only while it holds that much
// (or the last command): magcald must never have more unanswered, and every client is answered.
TEST(DeviceApi, ConcurrentCommandsNeverOverrunTheBridgesReceiveBuffer) {
  constexpr unsigned kClients = 12;
  constexpr std::size_t kHeld = MAGCAL_BRIDGE_RX_BUFFER - 1;
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "binary"});
  PlayedBridge identifying;
  ASSERT_TRUE(serve_until_known(pty, *daemon, identifying));
  std::vector<std::future<HttpResult>> clients;
  for (unsigned i = 0; i < kClients; ++i)
    clients.push_back(std::async(std::launch::async, [&] { return daemon->get("/device"); }));
  magcal::protocol::CommandParser parser;
  std::deque<magcal::protocol::CommandFrame> unanswered;
  std::size_t unanswered_bytes = 0, most_unanswered_bytes = 0;
  unsigned seen = 0, answered = 0;
  const bool all = wait_until(
      [&] {
        struct pollfd ready {};
        ready.fd = pty.master_fd();
        ready.events = POLLIN;
        if (::poll(&ready, 1, 10) == 1) {
          std::uint8_t buffer[256];
          const ssize_t n = ::read(pty.master_fd(), buffer, sizeof buffer);
          std::vector<magcal::protocol::CommandFrame> frames;
          if (n > 0) parser.feed(buffer, static_cast<std::size_t>(n), frames);
          for (const auto& frame : frames) {
            unanswered.push_back(frame);
            unanswered_bytes += MAGCAL_COMMAND_MAX_SIZE - MAGCAL_CMD_MAX_ARGS + frame.arg_count;
            ++seen;
          }
          most_unanswered_bytes = std::max(most_unanswered_bytes, unanswered_bytes);
        }
        // Answer the oldest only when the buffer is full, or nothing more can come.
        while (!unanswered.empty() &&
               (unanswered_bytes + MAGCAL_COMMAND_MAX_SIZE > kHeld || seen == kClients)) {
          const auto frame = unanswered.front();
          unanswered.pop_front();
          unanswered_bytes -= MAGCAL_COMMAND_MAX_SIZE - MAGCAL_CMD_MAX_ARGS + frame.arg_count;
          const std::uint8_t payload[MAGCAL_IDENTIFY_PAYLOAD] = {
              1, 0, MAGCAL_CHIP_HMC5883L, 'H', '4', '3', 75, 1, 1};
          std::vector<std::uint8_t> ack(MAGCAL_ACK_MAX_SIZE);
          ack.resize(magcal_ack_encode(ack.data(), frame.sequence, frame.command, MAGCAL_ACK_OK,
                                       payload, sizeof payload));
          pty.write(ack);
          ++answered;
        }
        return answered == kClients;
      },
      20s);
  std::printf("%u clients: at most %zu command bytes unanswered (the bridge holds %zu)\n", kClients,
              most_unanswered_bytes, kHeld);
  EXPECT_TRUE(all) << "answered " << answered << " of " << kClients;
  EXPECT_LE(most_unanswered_bytes, kHeld);
  for (auto& client : clients) EXPECT_EQ(client.get().status, 200);
}

// SIGTERM while a GET /device waits for a bridge that does not answer: the stop ends the
// command at once with its own reason (not a timeout, not "not connected"), the reply is sent,
// and the stop does not wait for the command's bound.
TEST(DeviceApi, SigtermWithACommandInFlightAnswersItAsStoppingAndExitsCleanly) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "binary"});
  PlayedBridge bridge;
  ASSERT_TRUE(serve_until_known(pty, *daemon, bridge));
  auto reply = std::async(std::launch::async, [&] { return daemon->get("/device"); });
  std::vector<magcal::protocol::CommandFrame> commands;
  ASSERT_TRUE(wait_for_command(pty, commands));  // its identify, left unanswered
  const auto signalled = std::chrono::steady_clock::now();
  daemon->send_signal(SIGTERM);
  const auto status = daemon->wait_exit(30s);
  const double stop_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - signalled).count();
  ASSERT_TRUE(status) << "still running 30 s after SIGTERM";
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << daemon->log_text();
  std::printf("SIGTERM with a command in flight: stopped in %.3f s\n", stop_s);
  const HttpResult answered = reply.get();
  EXPECT_EQ(answered.status, 503) << answered.body;
  const json error = answered.json()["error"];
  EXPECT_EQ(error["code"], "DEVICE_UNAVAILABLE") << answered.body;
  EXPECT_NE(error["message"].get<std::string>().find("stopping"), std::string::npos)
      << answered.body;
}

TEST(DeviceApi, ATextDeviceHasNoCommands) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "ascii"});
  const auto reply = daemon->post("/selftest");
  EXPECT_EQ(reply.status, 501) << reply.body;
  EXPECT_EQ(daemon->get("/device").status, 501);
  EXPECT_EQ(daemon->status()["device"]["commands_unavailable"], reply.json()["error"]["message"]);
}

// A text device whose every line is refused (a logger's ax..mz CSV on an ascii port) showed
// only as stale, with device.error null, while its lines came: /status and the log say every
// line is refused, with the first and the latest line's reason, once per episode; a sample
// ends the episode.
TEST(DeviceApi, ATextDeviceWhoseLinesAreAllRefusedSaysSoWithTheLinesReasons) {
  PtyPair pty;
  auto daemon =
      start_daemon({"--device", pty.slave_path(), "--format", "ascii", "--stale-after", "0.3"});
  ASSERT_TRUE(wait_until([&] { return connected(*daemon); }, 20s));
  const auto count = [](const std::string& text, const std::string& what) {
    std::size_t n = 0;
    for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
    return n;
  };
  const auto refused_said = [&](const std::string& what) {
    json error;
    const bool said = wait_until(
        [&] {
          error = daemon->status()["device"]["error"];
          return error.is_string() && error.get<std::string>().find(what) != std::string::npos;
        },
        20s);
    return said ? error.get<std::string>() : error.dump();
  };
  pty.write("ax,ay,az,mx,my,mz\n");
  for (int i = 0; i < 50; ++i) pty.write("-0.0969686,0.148642,-1.02146,-0.13622,0.2737,-0.17\n");
  const std::string error = refused_said("every line refused: 51 lines");
  EXPECT_NE(error.find("the first: line 1: no number on it (a header or a message)"),
            std::string::npos)
      << error;
  EXPECT_NE(error.find("the latest: line 51: 6 numbers, where a line holds 3 (x, y, z)"),
            std::string::npos)
      << error;
  EXPECT_TRUE(daemon->status()["device"]["stale"].get<bool>());
  EXPECT_TRUE(wait_until([&] { return count(daemon->log_text(), "every line refused") == 1; }, 20s))
      << daemon->log_text();
  for (int i = 0; i < 10; ++i) pty.write("1,2,3,4,5,6\n");
  refused_said("every line refused: 61 lines");

  pty.write("1,-1,2\n");  // a sample
  EXPECT_TRUE(wait_until([&] { return daemon->status()["device"]["error"].is_null(); }, 20s))
      << daemon->status()["device"].dump();
  pty.write("1,2,3,4\n");
  const std::string again = refused_said("every line refused: 1 lines");
  EXPECT_NE(again.find("the first: line 63: 4 numbers"), std::string::npos) << again;
  EXPECT_TRUE(wait_until([&] { return count(daemon->log_text(), "every line refused") == 2; }, 20s))
      << daemon->log_text();
  EXPECT_EQ(count(daemon->log_text(), "every line refused"), 2u) << daemon->log_text();
}

// A device that prints text lines and also answers the bridge's commands: magcald (format
// auto) sends identify on connect, the device prints lines, answers between two of them, and
// prints more. The ack is taken out before the text decoder: no bad line, every line a sample,
// none invented from the ack's bytes.
TEST(DeviceApi, ATextDeviceThatAnswersCommandsCountsNoBadLineAndInventsNoSample) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "auto"});
  std::vector<magcal::protocol::CommandFrame> commands;
  ASSERT_TRUE(wait_for_command(pty, commands));
  ASSERT_EQ(commands[0].command, MAGCAL_CMD_IDENTIFY);
  ASSERT_EQ(daemon->post("/start", "{}").status, 201);
  const auto print = [&](int first, int count) {
    for (int i = first; i < first + count; ++i)
      pty.write(std::to_string(i) + "," + std::to_string(-i) + "," + std::to_string(2 * i) + "\n");
  };
  print(1, 5);
  // The identify answer holds a CR (its length byte, 0x0D): raw, it would split into lines.
  const std::uint8_t payload[MAGCAL_IDENTIFY_PAYLOAD] = {
      1, 0, MAGCAL_CHIP_HMC5883L, 'H', '4', '3', 75, 1, 1};
  std::vector<std::uint8_t> ack(MAGCAL_ACK_MAX_SIZE);
  ack.resize(magcal_ack_encode(ack.data(), commands[0].sequence, commands[0].command, MAGCAL_ACK_OK,
                               payload, sizeof payload));
  pty.write(ack);
  print(6, 5);
  json status;
  EXPECT_TRUE(wait_until(
      [&] {
        status = daemon->status();
        const json c = status["counters"];
        return c["frames_ok"].get<int>() + c["bad_lines"].get<int>() >= 10;
      },
      20s))
      << status.dump();
  EXPECT_EQ(status["device"]["format"], "ascii") << status.dump();
  EXPECT_EQ(status["counters"]["bad_lines"], 0) << status.dump();
  EXPECT_EQ(status["counters"]["frames_ok"], 10) << status.dump();
  std::istringstream lines(daemon->get("/samples").body);
  std::string line;
  do {  // the comment lines (the session's chip), then the header
    std::getline(lines, line);
  } while (line.starts_with("#"));
  // Started before the first line, the session takes its lines' unit (--input-units counts).
  EXPECT_EQ(line, "x_counts,y_counts,z_counts");
  int i = 0;
  while (std::getline(lines, line)) {
    ++i;
    double x = 0, y = 0, z = 0;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf", &x, &y, &z), 3) << line;
    EXPECT_EQ(x, i) << line;
    EXPECT_EQ(y, -i) << line;
    EXPECT_EQ(z, 2 * i) << line;
  }
  EXPECT_EQ(i, 10);
}

// A binary frame whose last byte (the CRC's low byte) is A5, the first sync byte, and nothing
// after it: the frame is a sample in the read it came in. Holding that byte back as the
// possible start of an ack would leave the frame undecoded until more bytes came (the last
// frame before an unplug lost). Under auto too, where acks are taken out of the stream until
// the format is known.
TEST(DeviceApi, ABinaryFrameEndingInTheSyncByteIsDecodedWithoutWaitingForMoreBytes) {
  constexpr int kFrames = 4;
  std::vector<std::uint8_t> frames;
  std::uint16_t sequence = 1;
  for (std::int16_t x = 0; sequence <= kFrames; ++x) {
    std::uint8_t registers[6];
    magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, x, -100, 200);
    std::uint8_t frame[MAGCAL_FRAME_SIZE];
    magcal_frame_encode(frame, sequence, MAGCAL_CHIP_HMC5883L, 1, registers);
    // The others any, the last one ending in A5.
    if (sequence < kFrames || frame[MAGCAL_FRAME_SIZE - 1] == MAGCAL_FRAME_SYNC0) {
      frames.insert(frames.end(), frame, frame + MAGCAL_FRAME_SIZE);
      ++sequence;
    }
  }
  ASSERT_EQ(frames.back(), MAGCAL_FRAME_SYNC0);
  for (const std::string format : {"auto", "binary"}) {
    SCOPED_TRACE(format);
    PtyPair pty;
    auto daemon = start_daemon({"--device", pty.slave_path(), "--format", format});
    std::vector<magcal::protocol::CommandFrame> commands;
    ASSERT_TRUE(wait_for_command(pty, commands));
    pty.write(frames);
    json status;
    EXPECT_TRUE(wait_until(
        [&] {
          status = daemon->status();
          return status["counters"]["frames_ok"] == kFrames;
        },
        20s))
        << status.dump();
    EXPECT_EQ(status["device"]["format"], "binary") << status.dump();
    EXPECT_EQ(status["counters"]["bad_crc"], 0) << status.dump();
    EXPECT_EQ(status["counters"]["bytes_in"], frames.size()) << status.dump();
  }
}

// A bridge whose sensor is missing sends only heartbeats (FORMAT.md): under --format auto, as
// under binary, it is a binary bridge without its sensor, not a text device whose every line is
// refused (a heartbeat's length byte 0x0A ends a line for the text decoders). It answers no
// command, so only the heartbeats can decide. Heartbeats are frames: the bridge is alive, not
// stale, while they come, and stale once they stop.
TEST(DeviceApi, ABridgeSendingOnlyHeartbeatsIsBinaryWithoutASensorUnderAutoAndNotStale) {
  PtyPair pty;
  std::atomic<bool> running{true};
  std::thread heartbeats([&] {
    for (std::uint16_t sequence = 0; running; ++sequence) {
      std::vector<std::uint8_t> frame(MAGCAL_FRAME_SIZE);
      magcal_heartbeat_encode(frame.data(), sequence);
      if (!write_while(pty.master_fd(), frame, running)) return;
      struct timespec pause = {0, 10'000'000};  // a bridge's pace, not a wait for anything
      nanosleep(&pause, nullptr);
    }
  });
  auto daemon =
      start_daemon({"--device", pty.slave_path(), "--format", "auto", "--stale-after", "0.3"});
  const auto heartbeats_seen = [&] {
    return daemon->status()["counters"]["heartbeats"].get<int>();
  };
  ASSERT_TRUE(wait_until(
      [&] { return daemon->log_text().find("bridge connected, no sensor") != std::string::npos; },
      20s))
      << daemon->log_text();
  // 90 more at the 10 ms pace span about three times --stale-after with no reading: past the
  // point where stale (or every-line-refused) would be said of a device sending nothing.
  const int first = heartbeats_seen();
  ASSERT_TRUE(wait_until([&] { return heartbeats_seen() >= first + 90; }, 20s));
  const json status = daemon->status();
  const std::string metrics = daemon->get("/metrics").body;
  const std::string log = daemon->log_text();
  running = false;
  heartbeats.join();
  EXPECT_EQ(log.find(" is stale: "), std::string::npos) << log;
  EXPECT_EQ(log.find("every line refused"), std::string::npos) << log;
  EXPECT_EQ(status["device"]["format"], "binary") << status.dump();
  EXPECT_EQ(status["device"]["sensor"], "none") << status.dump();
  EXPECT_EQ(status["device"]["stale"], false) << status.dump();
  EXPECT_TRUE(status["device"]["error"].is_null()) << status.dump();
  EXPECT_EQ(status["counters"]["bad_lines"], 0) << status.dump();
  EXPECT_NE(metrics.find("\nmagcal_device_stale 0\n"), std::string::npos) << metrics;
  EXPECT_NE(metrics.find("\nmagcal_device_no_sensor 1\n"), std::string::npos) << metrics;
  // The heartbeats stopped: now it sends nothing, which is stale.
  EXPECT_TRUE(wait_until(
      [&] {
        return daemon->status()["device"]["stale"] == true &&
               daemon->log_text().find(" is stale: no frame for 300 ms") != std::string::npos;
      },
      20s))
      << daemon->status().dump() << daemon->log_text();
}

// A bridge that answers identify and sends nothing else (its stream off): the answer, CRC-valid,
// decides binary under auto.
TEST(DeviceApi, AnIdentifyAnswerAloneDecidesBinaryUnderAuto) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "auto"});
  PlayedBridge bridge;
  ASSERT_TRUE(serve_until_known(pty, *daemon, bridge));
  const json status = daemon->status();
  EXPECT_EQ(status["device"]["format"], "binary") << status.dump();
  EXPECT_TRUE(status["device"]["commands_unavailable"].is_null()) << status.dump();
  EXPECT_EQ(status["counters"]["frames_ok"], 0) << status.dump();
}

// A text device under auto: identify is asked at connect (the device may be a binary bridge),
// and never again once its lines said it sends text. Read from the device's side of the pty
// until the daemon's own clock is past every identify the retries would have written (one a
// second, five in all, from the connect).
TEST(DeviceApi, NoIdentifyIsWrittenToADeviceOnceItIsKnownToSendText) {
  PtyPair pty;
  auto daemon = start_daemon({"--device", pty.slave_path(), "--format", "auto"});
  std::vector<magcal::protocol::CommandFrame> commands;
  ASSERT_TRUE(wait_for_command(pty, commands));
  ASSERT_EQ(commands[0].command, MAGCAL_CMD_IDENTIFY);
  for (int i = 1; i <= 5; ++i) pty.write(std::to_string(i) + ",2,3\n");
  magcal::testing::PtyCommands written(pty);
  ASSERT_TRUE(wait_until(
      [&] {
        written.new_frames();  // written before the text was known: not asserted on
        return daemon->status()["device"]["format"] == "ascii";
      },
      20s));
  std::size_t later = 0;
  ASSERT_TRUE(wait_until(
      [&] {
        later += written.new_frames().size();
        const json age = daemon->status()["device"]["last_frame_age_s"];
        return age.is_number() && age.get<double>() > 5.5;
      },
      30s));
  later += written.new_frames().size();
  EXPECT_EQ(later, 0u) << later << " commands written after text was detected";
  EXPECT_EQ(daemon->get("/device").status, 501);
}

// What a played bridge's /device says, the bridge answering from a thread of its own meanwhile.
json device_reply(PtyPair& pty, const DaemonProcess& daemon, PlayedBridge& bridge,
                  std::uint8_t gain_code) {
  std::atomic<bool> serving{true};
  std::thread answering([&] {
    while (serving) bridge.serve(pty, gain_code, 10);
  });
  const auto reply = daemon.get("/device");
  serving = false;
  answering.join();
  return reply.status == 200 ? reply.json() : json(reply.body);
}

// gain_changes is the connection's: a change between sessions is in no session (its
// session_samples null, not the latest session's count), one while collecting names the
// session's count, the list keeps the newest 16, and a replug starts it anew.
TEST(DeviceApi, GainChangesAreTheConnectionsNewestAndNameASessionOnlyWhileOneCollects) {
  TempDir dir;
  const fs::path link = dir.path() / "bridge";
  auto pty = std::make_unique<PtyPair>();
  fs::create_symlink(pty->slave_path(), link);
  auto daemon = start_daemon({"--device", link.string(), "--format", "binary"});
  PlayedBridge bridge;
  ASSERT_TRUE(serve_until_known(*pty, *daemon, bridge));
  const auto frames_ok = [&](int n) {
    return wait_until([&] { return daemon->status()["counters"]["frames_ok"] == n; }, 20s);
  };
  // Between sessions: gain 1, then 5 (as a /device/config would make it).
  for (int i = 0; i < 3; ++i) bridge.frame(*pty, 1, 1090, 0, 0);
  for (int i = 0; i < 3; ++i) bridge.frame(*pty, 5, 390, 0, 0);
  ASSERT_TRUE(frames_ok(6));
  // A session: 4 samples at gain 5, then gain 1.
  ASSERT_EQ(daemon->post("/start", "{}").status, 201);
  for (int i = 0; i < 4; ++i) bridge.frame(*pty, 5, 390, 0, 0);
  for (int i = 0; i < 2; ++i) bridge.frame(*pty, 1, 1090, 0, 0);
  ASSERT_TRUE(frames_ok(12));
  json device = device_reply(*pty, *daemon, bridge, 1);
  ASSERT_TRUE(device.is_object()) << device.dump();
  ASSERT_EQ(device["gain_changes"].size(), 2u) << device.dump();
  EXPECT_EQ(device["gain_changes"][0]["from"], 1);
  EXPECT_EQ(device["gain_changes"][0]["to"], 5);
  EXPECT_TRUE(device["gain_changes"][0]["session_samples"].is_null()) << device.dump();
  EXPECT_EQ(device["gain_changes"][1]["from"], 5);
  EXPECT_EQ(device["gain_changes"][1]["to"], 1);
  EXPECT_EQ(device["gain_changes"][1]["session_samples"], 4) << device.dump();

  // 20 more changes, every frame at the other gain: 22 in all, the newest 16 kept.
  for (int i = 0; i < 20; ++i) bridge.frame(*pty, i % 2 == 0 ? 5 : 1, 0, 0, 0);
  ASSERT_TRUE(frames_ok(32));
  device = device_reply(*pty, *daemon, bridge, 1);
  ASSERT_TRUE(device.is_object()) << device.dump();
  ASSERT_EQ(device["gain_changes"].size(), 16u) << device.dump();
  // The session held 6 samples before these: the last change came at its 26th (index 25).
  EXPECT_EQ(device["gain_changes"][15]["session_samples"], 25) << device.dump();
  EXPECT_EQ(device["gain_changes"][0]["session_samples"], 10) << device.dump();

  // Replugged (another unit may be there): its list starts empty.
  pty->close_master();
  ASSERT_TRUE(wait_until([&] { return !connected(*daemon); }, 20s)) << daemon->log_text();
  pty = std::make_unique<PtyPair>();
  fs::remove(link);
  fs::create_symlink(pty->slave_path(), link);
  PlayedBridge replugged;
  ASSERT_TRUE(serve_until_known(*pty, *daemon, replugged));
  device = device_reply(*pty, *daemon, replugged, 1);
  ASSERT_TRUE(device.is_object()) << device.dump();
  EXPECT_TRUE(device["gain_changes"].empty()) << device.dump();
}

}  // namespace

// A port the daemon's user may not open is waited for, as an absent one is, and the log and
// device.error say what would let it: the device's group, or its mode when the group has no
// access. Run as nobody without groups; root (CI) would open any port.
TEST(DeviceApi, APortThatRefusesTheUserSaysWhichGroupOrModeWouldLetItOpen) {
  const struct group* dialout = ::getgrnam("dialout");
  ASSERT_NE(dialout, nullptr) << "Debian's dialout group";
  struct Case {
    mode_t mode;
    std::string hint;
  };
  for (const Case& c :
       {Case{0660,
             "Permission denied (magcald's user needs the device's group dialout: `usermod -aG "
             "dialout USER` and log in again, or under systemd SupplementaryGroups=dialout"},
        Case{0600,
             "Permission denied (its mode gives its group no read and write: a udev rule "
             "as systemd/99-magcal.rules sets GROUP=\"dialout\", MODE=\"0660\")"}}) {
    SCOPED_TRACE(c.mode);
    PtyPair pty;
    ASSERT_EQ(::chown(pty.slave_path().c_str(), 0, dialout->gr_gid), 0);
    ASSERT_EQ(::chmod(pty.slave_path().c_str(), c.mode), 0);
    TempDir dir("refused-port");
    DaemonConfig config = nobody_on_sim(nobody_state_dir(dir));
    config.args = {"--device", pty.slave_path()};
    DaemonProcess daemon(config);
    daemon.start();
    ASSERT_TRUE(daemon.wait_healthy(30s)) << daemon.log_text();
    const std::string said = "cannot open " + pty.slave_path() + ": " + c.hint;
    EXPECT_TRUE(wait_until([&] { return daemon.log_text().find(said) != std::string::npos; }, 10s))
        << daemon.log_text();
    EXPECT_NE(daemon.log_text().find("; waiting for the device"), std::string::npos)
        << daemon.log_text();
    const json device = daemon.status()["device"];
    EXPECT_FALSE(device["connected"].get<bool>()) << device.dump();
    EXPECT_NE(device["error"].get<std::string>().find(c.hint), std::string::npos) << device.dump();
  }
}
