// Runs a real program for the process tests: fork/exec with optional stdin/stdout/stderr files
// or a stdout pipe, and a bounded wait. Not posix_spawn: the child must set its parent-death
// signal between fork and exec (child_process.hpp).
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "child_process.hpp"

extern char** environ;

namespace magcal::testing {

struct Child {
  pid_t pid = -1;
  int stdout_pipe = -1;  // read end, when asked for
};

struct SpawnOptions {
  std::string stdin_path, stdout_path, stderr_path;
  bool stdout_to_pipe = false;
};

namespace detail {
// In the child: opens `path` onto `fd` (async-signal-safe calls only); exits 127 if it cannot.
inline void redirect(int fd, const char* path, int flags) {
  const int opened = ::open(path, flags, 0644);
  if (opened < 0 || ::dup2(opened, fd) < 0) ::_exit(127);
  ::close(opened);
}
}  // namespace detail

inline Child spawn(const std::vector<std::string>& argv, const SpawnOptions& options = {}) {
  // Everything the child needs is built before fork: the child of a threaded test may only call
  // async-signal-safe functions, and allocation is not one.
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  int pipe_fds[2] = {-1, -1};
  if (options.stdout_to_pipe && ::pipe2(pipe_fds, O_CLOEXEC) != 0)
    throw std::runtime_error("pipe failed");
  require_main_thread("spawn " + argv.at(0));
  const pid_t parent = ::getpid();
  Child child;
  child.pid = ::fork();
  if (child.pid == 0) {
    die_with_parent(parent);
    if (!options.stdin_path.empty()) detail::redirect(0, options.stdin_path.c_str(), O_RDONLY);
    if (options.stdout_to_pipe) {
      if (::dup2(pipe_fds[1], 1) < 0) ::_exit(127);
    } else if (!options.stdout_path.empty()) {
      detail::redirect(1, options.stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC);
    }
    if (!options.stderr_path.empty())
      detail::redirect(2, options.stderr_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC);
    ::execve(args[0], args.data(), environ);
    ::_exit(127);
  }
  if (child.pid < 0) throw std::runtime_error("cannot start " + argv[0]);
  if (options.stdout_to_pipe) {
    ::close(pipe_fds[1]);
    child.stdout_pipe = pipe_fds[0];
  }
  return child;
}

// Polls `done` every 10 ms until it returns true or `timeout` passes; returns its last value.
template <class Predicate>
bool poll_until(Predicate done, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return true;
}

// Waits for the child; kills it after `timeout`. Returns the exit status, or -signal.
inline int wait_for(const Child& child,
                    std::chrono::milliseconds timeout = std::chrono::seconds(60)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  int status = 0;
  for (;;) {
    const pid_t r = ::waitpid(child.pid, &status, WNOHANG);
    if (r == child.pid) break;
    if (std::chrono::steady_clock::now() > deadline) {
      ::kill(child.pid, SIGKILL);
      ::waitpid(child.pid, &status, 0);
      return -1000;  // timed out
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  return -WTERMSIG(status);
}

inline int run(const std::vector<std::string>& argv, const SpawnOptions& options = {}) {
  return wait_for(spawn(argv, options));
}

}  // namespace magcal::testing
