// DeviceRoutes: the HTTP face of the bridge's commands (web/API.md "Device"): GET /device,
// POST /device/config, POST /selftest. Runs on HTTP worker threads and waits there for the
// bridge's answer (at most kCommandTimeout); the I/O thread only writes and matches, so the
// serial read loop never waits for it. Self-test results are kept with the session.
#pragma once

#include <chrono>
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

  DeviceRoutes(DeviceReader& device, SessionStore& store);
  // For the built-in simulator: its frame rate now. identify's one rate byte cannot say a
  // `sim:rate=` the chip lacks (500 Hz), so device_json takes the rate from here and flags it.
  void set_simulator_rate(std::function<double()> rate_hz) {
    simulator_rate_hz_ = std::move(rate_hz);
  }

  web::Reply device();                               // GET /device: identify, live
  web::Reply configure(const nlohmann::json& body);  // POST /device/config
  web::Reply self_test();                            // POST /selftest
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

  DeviceReader& device_;
  SessionStore& store_;
  std::function<double()> simulator_rate_hz_;         // empty unless the device is the simulator
  mutable std::mutex mutex_;                          // guards self_tests_
  std::map<std::string, nlohmann::json> self_tests_;  // session id -> array of results
};

}  // namespace magcal::daemon
