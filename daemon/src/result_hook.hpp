// The fleet hook: after every stored fit and verification, `on_result` (a program and its
// arguments, no shell) runs with the path of a file of that one result appended, so a station
// can push results to its database or MES. Each run gets a file of its own, written just before
// the run and removed after it: runs queued behind a slow hook still see their own result, not
// the session's newest. It runs on a thread of its own, one run at a time, in a process group
// of its own that is killed at its timeout and at a stop: a slow or hanging hook never holds up
// collection, an HTTP worker or a stop. What it prints is read through a pipe and logged up to
// a bound. Failures are logged and counted.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace magcal::daemon {

struct ResultHookFigures {
  std::uint64_t runs = 0;      // hook runs started
  std::uint64_t failures = 0;  // runs that exited non-zero, died by a signal or could not start
  std::uint64_t timeouts = 0;  // runs killed at the timeout (also counted in failures)
  std::uint64_t dropped = 0;   // results not handed on because the queue was full
  // Results queued or running when magcald stopped or a reload removed the hook (not retried)
  std::uint64_t unsent = 0;
};

// Removes the run files a daemon stopped mid-run left in the state dir (at start, hook or not).
// `result_stored(seq)` says whether result `seq` is still served by /results, so the notice can
// say so truthfully (a file may be planted, or its result replaced by a newer fit).
void clear_stale_hook_runs(const std::filesystem::path& state_dir,
                           const std::function<bool(std::uint64_t)>& result_stored);

struct HookRun;  // how one run ended (result_hook.cpp)

class ResultHook {
 public:
  // `command`: the program and its arguments (split on whitespace by the caller's config),
  // empty for no hook; `state_dir`: the run files go in its "on-result" directory.
  ResultHook(std::vector<std::string> command, std::chrono::milliseconds timeout,
             std::filesystem::path state_dir);
  ~ResultHook();  // kills the current run's process group, logs and drops the queued runs
  ResultHook(const ResultHook&) = delete;
  ResultHook& operator=(const ResultHook&) = delete;

  // Queues one run; `content` is written as on-result/<name> and that path is the run's last
  // argument. Never waits. Without a command, nothing is queued.
  void submit(std::string name, std::string content);
  ResultHookFigures figures();
  // A reload's new command and timeout: the runs that start from now on use them (empty: no
  // hook; queued results are dropped, as a daemon without a hook makes none).
  void reconfigure(std::vector<std::string> command, std::chrono::milliseconds timeout);
  bool configured();

 private:
  struct Run {
    std::string name;     // file name in on-result/, unique per result ("<result_seq>.json")
    std::string content;  // the file's bytes
  };
  void worker();
  void run_once(const Run& run, const std::vector<std::string>& command,
                std::chrono::milliseconds timeout);
  // Logs each queued run as unsent (`why`) and counts it; under mutex_.
  void drop_queued(const std::string& why);
  bool stopping();
  // `command` on `result_file`; returns once it has exited or been killed at `timeout` or by a
  // stop.
  void spawn_and_wait(const std::filesystem::path& result_file,
                      const std::vector<std::string>& command, std::chrono::milliseconds timeout);
  // Logs how the run of `program` ended and counts it in figures_.
  void record_outcome(const HookRun& run, const std::string& program,
                      const std::filesystem::path& result_file, std::chrono::milliseconds timeout);

  std::vector<std::string> command_;   // under mutex_
  std::chrono::milliseconds timeout_;  // under mutex_
  const std::filesystem::path state_dir_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<Run> queue_;
  bool stopping_ = false;
  ResultHookFigures figures_;
  std::thread thread_;
};

// Splits a config value into a program and its arguments on spaces and tabs (no quoting: the
// hook is not a shell command line). Throws std::invalid_argument for an empty value or a
// program that is not an absolute path to a regular file this process may execute (checked
// now, so a start or a reload refuses it rather than the first fit failing).
std::vector<std::string> parse_hook_command(const std::string& text);

}  // namespace magcal::daemon
