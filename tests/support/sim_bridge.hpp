// The test playing a USB bridge: BridgeSimulator frames (sequence-numbered, so every frame is
// accounted for) written into a pty master, at once or paced on a thread as a live stream.
//   Reading   one reading as the daemon stores it (counts)
//   Bridge    the simulated sensor; remembers every reading it emitted, in order
//   Streamer  a Bridge sending one frame every 1/rate_hz on its own thread
#pragma once

#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

#include "daemon_harness.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::testing {

struct Reading {
  double x = 0, y = 0, z = 0;
  bool operator==(const Reading&) const = default;
};

// The simulated sensor (its default truth, full sphere, binary frames unless `options` say
// otherwise). sent() lets a test check that what the daemon kept is exactly what was sent.
class Bridge {
 public:
  explicit Bridge(std::uint64_t seed = 1) : Bridge(seeded(seed)) {}
  explicit Bridge(const sim::SimOptions& options) : simulator_(options) {}

  // The bytes of the next `count` frames; their readings are appended to sent().
  std::vector<std::uint8_t> frames(int count) {
    std::vector<std::uint8_t> bytes;
    std::lock_guard lock(mutex_);
    for (int i = 0; i < count; ++i) {
      const auto frame = simulator_.next_frame(bytes);
      sent_.push_back({frame.x, frame.y, frame.z});
    }
    return bytes;
  }
  void send(PtyPair& pty, int count) { pty.write(frames(count)); }
  std::vector<Reading> sent() const {
    std::lock_guard lock(mutex_);
    return sent_;
  }
  std::size_t sent_count() const {
    std::lock_guard lock(mutex_);
    return sent_.size();
  }
  // Forget what was sent so far (a new session starts counting here).
  void clear_sent() {
    std::lock_guard lock(mutex_);
    sent_.clear();
  }

 private:
  static sim::SimOptions seeded(std::uint64_t seed) {
    sim::SimOptions o;
    o.seed = seed;
    o.format = protocol::Format::binary;
    return o;
  }
  sim::BridgeSimulator simulator_;
  mutable std::mutex mutex_;
  std::vector<Reading> sent_;
};

// Writes all of `bytes` to `fd`, waiting for room at most 50 ms at a time and giving up when
// `keep_going` turns false (the daemon may be dead and the pty buffer full). True when all went.
inline bool write_while(int fd, const std::vector<std::uint8_t>& bytes,
                        const std::atomic<bool>& keep_going) {
  std::size_t done = 0;
  while (done < bytes.size()) {
    if (!keep_going) return false;
    struct pollfd waiting = {fd, POLLOUT, 0};
    if (::poll(&waiting, 1, 50) <= 0) continue;
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      return false;
    }
    done += static_cast<std::size_t>(n);
  }
  return true;
}

// A bridge streaming one frame every 1/rate_hz on its own thread (catching up after a stall,
// as a real bridge's FIFO would). stop() returns promptly even if nobody reads the pty.
class Streamer {
 public:
  Streamer(Bridge& bridge, int master_fd, double rate_hz)
      : bridge_(bridge),
        master_fd_(master_fd),
        period_(std::chrono::nanoseconds(static_cast<long>(1e9 / rate_hz))) {
    thread_ = std::thread([this] { run(); });
  }
  ~Streamer() { stop(); }
  Streamer(const Streamer&) = delete;
  Streamer& operator=(const Streamer&) = delete;

  void stop() {
    running_ = false;
    if (thread_.joinable()) thread_.join();
  }
  // Frames fully written into the pty so far.
  std::uint64_t written() const { return written_; }

 private:
  void run() {
    auto next = std::chrono::steady_clock::now();
    while (running_) {
      if (!write_while(master_fd_, bridge_.frames(1), running_)) break;
      ++written_;
      next += period_;
      std::this_thread::sleep_until(next);
    }
  }
  Bridge& bridge_;
  const int master_fd_;
  const std::chrono::nanoseconds period_;
  std::atomic<bool> running_{true};
  std::atomic<std::uint64_t> written_{0};
  std::thread thread_;
};

}  // namespace magcal::testing
