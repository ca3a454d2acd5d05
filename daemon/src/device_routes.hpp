// DeviceRoutes: the HTTP face of the bridge's commands (web/API.md "Device"): GET /device,
// POST /device/config, POST /selftest. Runs on HTTP worker threads and waits there for the
// bridge's answer (at most kCommandTimeout); the I/O thread only writes and matches, so the
// serial read loop never waits for it. A self-test is kept with the session collecting when it
// ran; one run while none collects is the device's pending self-test
// (<state-dir>/pending_selftest.json) until the next session started on the same bridge takes
// it, if the unit is still the one tested (same connection, sensor never lost, the bridge never
// silent, at most kPendingSelfTestMaxAge old); else it is kept marked `not_taken` with why, and
// never taken.
// Both files are read back at start; a session's is only appended to.
#pragma once

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "device_reader.hpp"
#include "magcal/web/service.hpp"
#include "session_store.hpp"

namespace magcal::daemon {

class DeviceRoutes {
 public:
  // How long a command may go unanswered before the reply is 504. The bridge answers identify
  // in ~3 ms and a self-test in ~45 ms (HIL); a USB-serial adapter adds up to 16 ms each way.
  static constexpr std::chrono::milliseconds kCommandTimeout{2000};

  // A session takes a pending self-test run at most this long before its start. On a bench
  // the test is run just before POST /start (the unit clamped, the cable in); a test older
  // than that may be of a unit swapped without a replug the bridge could see (a bridge
  // without heartbeats), and running it again costs ~45 ms.
  static constexpr std::chrono::minutes kPendingSelfTestMaxAge{10};
  // The newest pending self-tests kept: a bench runs one or two (a rerun after a fail) between
  // sessions; the rest are records of tests no session took. ~0.7 KB each, and the file is
  // rewritten and fsynced per test.
  static constexpr std::size_t kMaxPendingSelfTests = 10;

  // The UTC time now: a self-test's `at` (to the millisecond) and the time its age is judged
  // by. A test moves it to judge kPendingSelfTestMaxAge without waiting ten minutes.
  using WallClock = std::function<std::chrono::system_clock::time_point()>;

  // Reads the pending self-tests and the latest session's self-tests from `state_dir` (after
  // store.load()).
  DeviceRoutes(
      DeviceReader& device, SessionStore& store, std::filesystem::path state_dir,
      WallClock now = [] { return std::chrono::system_clock::now(); });
  ~DeviceRoutes();
  DeviceRoutes(const DeviceRoutes&) = delete;
  DeviceRoutes& operator=(const DeviceRoutes&) = delete;
  // For the built-in simulator: its frame rate now. identify's one rate byte cannot say a
  // `sim:rate=` the chip lacks (500 Hz), so device_json takes the rate from here and flags it.
  void set_simulator_rate(std::function<double()> rate_hz) {
    simulator_rate_hz_ = std::move(rate_hz);
  }

  web::Reply device();                               // GET /device: identify, live
  web::Reply configure(const nlohmann::json& body);  // POST /device/config
  web::Reply self_test();                            // POST /selftest
  // After POST /start: `session` (its JSON) takes the pending self-tests of its bridge.
  void session_started(const nlohmann::json& session);
  // /status device.bridge: what identify said on this connection (null before it answered, and
  // when `commands_unavailable`: /device would be a 501), no command sent. The caller passes
  // the reason it shows beside it, so one reply cannot contradict itself.
  nlohmann::json status_json(bool commands_unavailable) const;
  // /status device.self_test: whether a POST /selftest waits for the bridge now and the newest
  // answered since start ({at, pass, session_id}, null before one), so a page shows a test that
  // another client runs, also while a session collects, without asking the bridge.
  nlohmann::json self_test_status_json() const;
  // Why the device takes no commands (a text format, identify unanswered), null if it may.
  // /status device.commands_unavailable and every command route's 501 both say this.
  std::optional<std::string> commands_unavailable_reason() const;

 private:
  // Sends one command and waits; an error reply when there is no usable answer.
  std::optional<web::Reply> ask(protocol::Command command, std::vector<std::uint8_t> args,
                                CommandResult& result);
  std::optional<web::Reply> commands_unavailable() const;
  nlohmann::json device_json(const protocol::BridgeIdentity& identity) const;
  std::string session_id() const;  // the current (or latest) session, "" when none

  // A list of self-test results as kept in a file {"self_tests": [...]}.
  struct SelfTests {
    nlohmann::json list = nlohmann::json::array();
    // The file was read (or is absent, or was set aside as damaged): it may be written. Until
    // then a test is kept in memory only, so a file that could not be read is never replaced
    // by a list that lacks its entries.
    bool file_read = false;
  };
  // `tests` with its file's entries in front, read now unless read before (a damaged file is
  // set aside, an invalid entry skipped and its file set aside; a file that cannot be read is
  // left alone, listed in storage.unreadable and read again next time).
  void read_file_locked(SelfTests& tests, const std::filesystem::path& file);
  SelfTests& session_tests_locked(const std::string& session_id);
  void write_pending_locked();
  bool store_session_tests_locked(const std::string& session_id);
  // pending_ with its file's entries, read now unless read before; those are settled. True
  // when settling changed one (the file is to be written).
  bool read_pending_locked();
  // The first `loaded` pending tests, read from the file: one a session took whose
  // selftest.json holds it is dropped; every other one is marked not taken (magcald was down:
  // another unit may be there now).
  bool settle_loaded_pending_locked(std::size_t loaded);
  // Marks each pending test no session may take now (not_taken: why); true if one was.
  bool expire_pending_locked();
  void trim_pending_locked();  // the newest kMaxPendingSelfTests
  // After each sync: the taken tests whose session's selftest.json is on disk leave the
  // pending file.
  void after_sync();

  DeviceReader& device_;
  SessionStore& store_;
  const StateDir state_dir_;
  const WallClock now_;
  std::function<double()> simulator_rate_hz_;  // empty unless the device is the simulator
  mutable std::mutex mutex_;                   // guards self_tests_, pending_ and latest_self_test_
  std::map<std::string, SelfTests> self_tests_;  // session id -> its results, as in its file
  SelfTests pending_;  // run while no session collected, each with the bridge it ran on
  // The unit the pending tests not marked not_taken ran on (all of them: a test of another
  // epoch marks those before it).
  std::optional<UnitEpoch> pending_epoch_;
  // Tests a session took that its selftest.json does not hold on disk yet: they stay in the
  // pending file until it does, so a crash never loses them.
  struct Taken {
    nlohmann::json tests = nlohmann::json::array();
    bool handed = false;  // given to store_.store_document (its file could be read)
  };
  std::map<std::string, Taken> taken_unsaved_;  // by session id
  std::atomic<int> self_tests_running_{0};      // POST /selftest requests not answered yet
  nlohmann::json latest_self_test_;             // {at, pass, session_id} of the newest answered
  // Self-test files that could not be read, with what storage.unreadable says of each.
  std::map<std::filesystem::path, std::string> unreadable_;
};

}  // namespace magcal::daemon
