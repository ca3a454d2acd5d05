// `--device sim`: the bridge simulator behind a pseudo-tty, in-process. An Asio timer writes
// BridgeSimulator frames into the master at the simulated output rate; the daemon opens the
// slave path through the very same serial code as real hardware. Commands the daemon writes
// to the slave are read from the master at each tick and answered by the simulator (acks in
// the same byte stream, as a real bridge sends them).
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>

#include "magcal/sim/simulator.hpp"

namespace magcal::daemon {

class SimBridge {
 public:
  // Opens the pty pair (raw); throws std::runtime_error on failure.
  SimBridge(boost::asio::io_context& io, const sim::SimOptions& options);
  ~SimBridge();
  SimBridge(const SimBridge&) = delete;
  SimBridge& operator=(const SimBridge&) = delete;

  const std::string& slave_path() const { return slave_path_; }
  // The rate the frames are paced at now (0 = as fast as the pty takes them), which may be one
  // the chip lacks; any thread may ask.
  double rate_hz() const { return rate_hz_.load(); }
  void start();
  void stop();

 private:
  void schedule();
  void on_timer();
  void write_pending();
  void read_commands();  // from the master: the daemon's commands, answered into pending_
  void set_period();     // from the simulator's current rate

  boost::asio::steady_timer timer_;
  sim::BridgeSimulator simulator_;
  std::optional<std::uint64_t> count_;  // frames to emit, nullopt = forever
  std::chrono::nanoseconds period_;     // 0 = as fast as the pty takes them
  std::atomic<double> rate_hz_{0};      // what period_ was set from, for rate_hz()
  std::chrono::steady_clock::time_point next_frame_at_;
  std::chrono::steady_clock::time_point last_write_at_{};
  std::vector<std::uint8_t> pending_;  // bytes generated but not yet taken by the pty
  protocol::CommandParser commands_;
  int master_fd_ = -1;
  int slave_fd_ = -1;  // held open so the master never sees "no slave" while the reader reopens
  std::string slave_path_;
  bool stopped_ = false;
};

}  // namespace magcal::daemon
