// DeviceRoutes: the HTTP face of the bridge's commands (web/API.md "Device"): GET /device,
// POST /device/config, POST /selftest. Runs on HTTP worker threads and waits there for the
// bridge's answer (at most kCommandTimeout); the I/O thread only writes and matches, so the
// serial read loop never waits for it. A self-test is kept with the session collecting when it
// ran; one run while none collects is the device's pending self-test
// (<state-dir>/pending_selftest.json) until the next session started on the same bridge takes
// it. Both files are read back at start and only ever appended to.
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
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

  // Reads the pending self-tests and the latest session's self-tests from `state_dir` (after
  // store.load()).
  DeviceRoutes(DeviceReader& device, SessionStore& store, std::filesystem::path state_dir);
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
  // set aside, a file that cannot be read left alone and read again next time).
  static void read_file_locked(SelfTests& tests, const std::filesystem::path& file);
  SelfTests& session_tests_locked(const std::string& session_id);
  void write_pending_locked();
  bool store_session_tests_locked(const std::string& session_id);

  DeviceReader& device_;
  SessionStore& store_;
  const StateDir state_dir_;
  std::function<double()> simulator_rate_hz_;    // empty unless the device is the simulator
  mutable std::mutex mutex_;                     // guards self_tests_ and pending_
  std::map<std::string, SelfTests> self_tests_;  // session id -> its results, as in its file
  SelfTests pending_;  // run while no session collected, each with the bridge it ran on
};

}  // namespace magcal::daemon
