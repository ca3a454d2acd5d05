// A small harness for end-to-end tests of magcald: real processes, real ptys, real HTTP.
//   TempDir        (temp_dir.hpp) a directory under $TMPDIR removed with everything in it
//   PtyPair        a pseudo-tty in raw mode; the slave path is the "device", the master the bridge
//   DaemonProcess  fork/exec magcald with a temp state dir and a free port, wait for /health,
//                  signals, kill -9, its stderr in a file, its fd count, RSS and CPU time
//   HttpResult / http_get / http_post   a thin httplib::Client wrapper with JSON parsing
//   session_samples / connected          what /status says of the session and the device
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <ctime>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "child_process.hpp"
#include "temp_dir.hpp"

namespace magcal::testing {

// Path of the magcald binary under test (compiled in by CMake).
std::filesystem::path magcald_path();

// A pseudo-tty pair, both ends raw. Closing the master is what a pulled USB cable looks like
// to the reader of the slave (read() fails with EIO).
class PtyPair {
 public:
  PtyPair();
  ~PtyPair();
  PtyPair(const PtyPair&) = delete;
  PtyPair& operator=(const PtyPair&) = delete;

  const std::string& slave_path() const { return slave_path_; }
  int master_fd() const { return master_fd_; }
  // Our own fd on the slave side: what is written to it reaches the master, as the daemon's
  // writes do (the bridge's receive direction).
  int slave_fd() const { return slave_fd_; }
  bool is_open() const { return master_fd_ >= 0; }
  // Writes all bytes to the master (blocking until the pty buffer takes them).
  void write(const std::vector<std::uint8_t>& bytes);
  void write(const std::string& text);
  // "Unplugs": closes the master (and our slave fd), the slave path disappears.
  void close_master();

 private:
  int master_fd_ = -1;
  int slave_fd_ = -1;  // kept open so writes to the master never fail before the daemon opens it
  std::string slave_path_;
};

struct HttpResult {
  int status = 0;  // 0 when the connection failed
  std::string body;
  std::string content_type;
  std::map<std::string, std::string> headers;  // reply headers as named by the server
  // The body parsed as JSON (null when it is not JSON).
  nlohmann::json json() const;
};

HttpResult http_get(int port, const std::string& path,
                    const std::optional<std::string>& token = std::nullopt);
HttpResult http_post(int port, const std::string& path, const std::string& body = "",
                     const std::optional<std::string>& token = std::nullopt);

// A wait's bound only ends a wait that is failing, so a passing test never reaches it. Bounds are
// written for an idle machine and stretched by this much, so that a shared machine whose cores are
// busy with other builds does not fail a test that would pass.
inline constexpr int kBoundStretch = 4;

// Polls `predicate` every 20 ms until it returns true or kBoundStretch times `timeout` passes;
// returns its last value.
template <class Predicate>
bool wait_until(Predicate predicate, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout * kBoundStretch;
  while (true) {
    if (predicate()) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    struct timespec pause = {0, 20'000'000};
    nanosleep(&pause, nullptr);
  }
}

struct DaemonConfig {
  std::vector<std::string> args;  // extra arguments (e.g. {"--device", pty.slave_path()})
  // State dir; empty = a fresh one inside the process's own TempDir.
  std::filesystem::path state_dir;
  bool add_state_dir = true;     // pass --state-dir
  bool add_listen = true;        // pass --listen 127.0.0.1:0 (the port is read from the log)
  std::vector<std::string> env;  // extra "NAME=value" entries
  // Run magcald through this command (e.g. kAsNobody); it must exec magcald in the same process,
  // so pid() and signals still reach the daemon, and keep the parent-death signal.
  std::vector<std::string> command_prefix;
};

class DaemonProcess {
 public:
  explicit DaemonProcess(DaemonConfig config);
  // Sends SIGKILL if still running, reaps.
  ~DaemonProcess();
  DaemonProcess(const DaemonProcess&) = delete;
  DaemonProcess& operator=(const DaemonProcess&) = delete;

  // Forks and execs magcald (stderr and stdout into log_path()).
  void start();
  // Waits until the log names the bound port and /health answers 200. False on timeout or exit.
  bool wait_healthy(std::chrono::milliseconds timeout = std::chrono::milliseconds(10000));
  // Waits for the process to exit; returns its wait() status, nullopt on timeout.
  std::optional<int> wait_exit(std::chrono::milliseconds timeout);
  void send_signal(int signal_number);
  void kill9();  // SIGKILL and reap
  bool running();

  pid_t pid() const { return pid_; }
  int port() const { return port_; }
  const std::filesystem::path& state_dir() const { return state_dir_; }
  std::filesystem::path log_path() const;
  std::string log_text() const;

  HttpResult get(const std::string& path) const { return http_get(port_, path, token_); }
  HttpResult post(const std::string& path, const std::string& body = "") const {
    return http_post(port_, path, body, token_);
  }
  void set_token(std::optional<std::string> token) { token_ = std::move(token); }
  // GET /status as JSON (null when it did not answer 200).
  nlohmann::json status() const;

  // From /proc/PID: open descriptors, resident memory (kB), user+system CPU time (s).
  std::size_t fd_count() const;
  std::size_t vm_rss_kb() const;
  double cpu_seconds() const;

 private:
  DaemonConfig config_;
  TempDir work_;
  std::filesystem::path state_dir_;
  pid_t pid_ = -1;
  int port_ = 0;
  std::optional<std::string> token_;
  int run_ = 0;  // increments per start(), so each run has its own log file
};

// The current session's sample count per /status (0 when there is none or it did not answer).
std::uint64_t session_samples(const DaemonProcess& daemon);
// True when /status says the device is open.
bool connected(const DaemonProcess& daemon);

}  // namespace magcal::testing
