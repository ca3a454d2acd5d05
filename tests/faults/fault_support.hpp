// Helpers of the fault tests, which play a USB bridge (tests/support/sim_bridge.hpp) and read
// the daemon back over HTTP, from its state dir and from /proc: what it kept compared with what
// was sent, its fds and ptys, a clean exit. Built on tests/support's harness.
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
#include "daemon_on.hpp"
#include "sim_bridge.hpp"
#include "text_files.hpp"

namespace magcal::faults {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace magcal::testing;  // the harness of tests/support
using nlohmann::json;
using Clock = std::chrono::steady_clock;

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

// A daemon on `device` that serves counts, so what it serves compares exactly with the frames
// sent (no gain conversion).
inline std::unique_ptr<DaemonProcess> daemon_on(const std::string& device,
                                                const std::vector<std::string>& extra = {},
                                                const fs::path& state_dir = {},
                                                const std::vector<std::string>& env = {}) {
  std::vector<std::string> args = {"--units", "counts"};
  args.insert(args.end(), extra.begin(), extra.end());
  return magcal::testing::daemon_on(device, args, state_dir, env);
}

// Parses "x,y,z" CSV (header first) into readings; a malformed line fails the test.
inline std::vector<Reading> parse_samples_csv(const std::string& text) {
  std::vector<Reading> readings;
  std::istringstream in(text);
  std::string line;
  bool header = true;
  while (std::getline(in, line)) {
    if (line.starts_with("# chip: ")) continue;  // /samples names the chip before its header
    if (header) {
      // samples.csv on disk or /samples, both naming their unit (older files: "x,y,z").
      EXPECT_TRUE(line == "x,y,z" || line == "x_counts,y_counts,z_counts" ||
                  line == "x_uT,y_uT,z_uT")
          << line;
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

// The readings of `text`'s whole lines, a last line cut short left out: a file read while the
// daemon appends to it can end mid-line (a write() becomes visible page by page), and so can
// one a full disk cut.
inline std::vector<Reading> parse_whole_sample_lines(const std::string& text) {
  return parse_samples_csv(text.substr(0, text.rfind('\n') + 1));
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
