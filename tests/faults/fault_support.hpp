// Helpers of the fault tests: the test plays a USB bridge by writing BridgeSimulator
// binary frames (sequence-numbered, so every frame is accounted for) into a pty master, on a
// paced thread when a test needs a live stream, and reads the daemon back over HTTP, from its
// state dir and from /proc. Built on tests/support's harness (DaemonProcess, PtyPair, TempDir).
#pragma once

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "daemon_harness.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::faults {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using magcal::testing::DaemonConfig;
using magcal::testing::DaemonProcess;
using magcal::testing::PtyPair;
using magcal::testing::TempDir;
using magcal::testing::wait_until;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// One reading as the daemon stores it (counts).
struct Reading {
  double x = 0, y = 0, z = 0;
  bool operator==(const Reading&) const = default;
};

// The simulated sensor (thesis K_m, b_m, full sphere) behind a bridge speaking the binary format.
// Remembers every reading it emitted, in order, so a test can check what the daemon kept is
// exactly a prefix of what was sent.
class Bridge {
 public:
  explicit Bridge(std::uint64_t seed = 1) : simulator_(options(seed)) {}

  // The bytes of the next `frames` frames; their readings are appended to sent().
  std::vector<std::uint8_t> frames(int frames) {
    std::vector<std::uint8_t> bytes;
    std::lock_guard lock(mutex_);
    for (int i = 0; i < frames; ++i) {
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
  static sim::SimOptions options(std::uint64_t seed) {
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
    auto next = Clock::now();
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

inline std::uint64_t session_samples(const DaemonProcess& daemon) {
  const json status = daemon.status();
  if (!status.is_object() || !status["session"].is_object()) return 0;
  return status["session"]["samples"].get<std::uint64_t>();
}

inline bool connected(const DaemonProcess& daemon) {
  const json status = daemon.status();
  return status.is_object() && status["device"]["connected"] == true;
}

// Environment for a daemon whose RSS a test measures. Under AddressSanitizer freed memory sits
// in a quarantine (256 MB by default) instead of being reused, so RSS would climb with every
// allocation; without the quarantine it shows what the daemon itself holds (the other checks
// stay on). Without ASan the variable is ignored.
inline std::vector<std::string> rss_measuring_env() {
  const char* inherited = std::getenv("ASAN_OPTIONS");
  std::string options = inherited != nullptr ? inherited : "";
  if (!options.empty()) options += ":";
  return {"ASAN_OPTIONS=" + options + "quarantine_size_mb=0"};
}

// The daemon under test is built like the test (CI's asan stage builds everything with
// -fsanitize=address). ASan's allocator keeps metadata and stack traces of its own that RSS
// includes, so memory bounds are looser there; its LeakSanitizer checks the daemon's exit.
#if defined(__SANITIZE_ADDRESS__)
inline constexpr bool kUnderAsan = true;
#else
inline constexpr bool kUnderAsan = false;
#endif

// SIGTERMs the daemon and expects a clean exit 0 within 5 s (under ASan this includes the
// LeakSanitizer check at exit: a leak makes the exit status non-zero).
inline void expect_clean_exit(DaemonProcess& daemon) {
  daemon.send_signal(SIGTERM);
  const auto status = daemon.wait_exit(5s);
  ASSERT_TRUE(status) << "still running 5 s after SIGTERM";
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << "exit status " << *status << "\n"
                                                               << daemon.log_text().substr(0, 8000);
}

// A daemon on `device` (binary format), healthy and with the device open.
inline std::unique_ptr<DaemonProcess> daemon_on(const std::string& device,
                                                const std::vector<std::string>& extra = {},
                                                const fs::path& state_dir = {},
                                                const std::vector<std::string>& env = {}) {
  DaemonConfig config;
  // Counts, so what is served compares exactly with the frames sent (no gain conversion).
  config.args = {"--device", device, "--format", "binary", "--units", "counts"};
  config.args.insert(config.args.end(), extra.begin(), extra.end());
  config.state_dir = state_dir;
  config.env = env;
  auto daemon = std::make_unique<DaemonProcess>(config);
  daemon->start();
  EXPECT_TRUE(daemon->wait_healthy()) << daemon->log_text();
  EXPECT_TRUE(wait_until([&] { return connected(*daemon); }, 5s)) << daemon->log_text();
  return daemon;
}

// Parses "x,y,z" CSV (header first) into readings; a malformed line fails the test.
inline std::vector<Reading> parse_samples_csv(const std::string& text) {
  std::vector<Reading> readings;
  std::istringstream in(text);
  std::string line;
  bool header = true;
  while (std::getline(in, line)) {
    if (header) {
      // samples.csv on disk, or /samples naming its unit.
      EXPECT_TRUE(line == "x,y,z" || line == "x_counts,y_counts,z_counts") << line;
      header = false;
      continue;
    }
    Reading r;
    double* axes[3] = {&r.x, &r.y, &r.z};
    const char* cursor = line.data();
    const char* const end = line.data() + line.size();
    for (int axis = 0; axis < 3; ++axis) {
      const auto [next, error] = std::from_chars(cursor, end, *axes[axis]);
      EXPECT_EQ(error, std::errc()) << "bad sample line '" << line << "'";
      cursor = next + (axis < 2 ? 1 : 0);
    }
    readings.push_back(r);
  }
  return readings;
}

inline std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// True when `kept` is exactly the first kept.size() readings of `sent`.
inline bool is_prefix(const std::vector<Reading>& kept, const std::vector<Reading>& sent) {
  if (kept.size() > sent.size()) return false;
  for (std::size_t i = 0; i < kept.size(); ++i)
    if (!(kept[i] == sent[i])) return false;
  return true;
}

// Waits until the daemon's open-fd count holds still for 300 ms (HTTP connections of the
// previous requests closing), then returns it.
inline std::size_t settled_fd_count(const DaemonProcess& daemon) {
  std::size_t last = daemon.fd_count();
  auto stable_since = Clock::now();
  const auto deadline = Clock::now() + 5s;
  while (Clock::now() < deadline && Clock::now() - stable_since < 300ms) {
    std::this_thread::sleep_for(20ms);
    const std::size_t now = daemon.fd_count();
    if (now != last) {
      last = now;
      stable_since = Clock::now();
    }
  }
  return last;
}

// The targets of the daemon's open fds that are ptys (/dev/pts/N).
inline std::vector<std::string> open_ptys(const DaemonProcess& daemon) {
  std::vector<std::string> ptys;
  std::error_code error;
  for (const auto& entry :
       fs::directory_iterator("/proc/" + std::to_string(daemon.pid()) + "/fd", error)) {
    const auto target = fs::read_symlink(entry.path(), error);
    if (!error && target.string().rfind("/dev/pts/", 0) == 0) ptys.push_back(target.string());
  }
  return ptys;
}

}  // namespace magcal::faults
