#include "result_hook.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <variant>

#include "log.hpp"
#include "storage.hpp"

extern char** environ;

namespace magcal::daemon {
namespace {

// Results waiting for the hook; beyond this the hook is far behind and new ones are dropped
// (counted) rather than held without bound.
constexpr std::size_t kMaxQueued = 64;

// The run files' directory in the state dir (removed files only; nothing reads it at load).
constexpr const char* kRunDirectory = "on-result";

// What one run may put into magcald's log: a hook that prints megabytes must not fill the
// journal; the first bytes are where a shell's or curl's error message is.
constexpr std::size_t kOutputLogged = 4096;

// How often the worker looks at the hook while it prints nothing: it needs no SIGCHLD handler,
// which would be shared with the rest of the daemon, and a stop waits at most this long.
constexpr int kPollMs = 20;

// Everything a run printed, stdout and stderr in one pipe (so their order is kept): the head is
// logged, the rest only counted.
struct HookOutput {
  std::string head;
  std::uint64_t cut = 0;  // bytes after the head, read and not logged

  // Reads what is there without blocking; false once every writer has closed the pipe.
  bool read_from(int fd) {
    char buffer[65536];
    while (true) {
      const ssize_t n = ::read(fd, buffer, sizeof buffer);
      if (n == 0) return false;
      if (n < 0) return errno == EINTR || errno == EAGAIN;
      const std::size_t room = kOutputLogged - std::min(head.size(), kOutputLogged);
      const std::size_t kept = std::min(room, static_cast<std::size_t>(n));
      head.append(buffer, kept);
      cut += static_cast<std::size_t>(n) - kept;
    }
  }

  // One log line per line printed, each naming the hook; then how much was cut.
  void write_to_log(LogLevel level, const std::string& program) const {
    std::size_t start = 0;
    while (start < head.size()) {
      std::size_t end = head.find('\n', start);
      if (end == std::string::npos) end = head.size();
      log::write(level, "on_result: " + program + ": " + head.substr(start, end - start));
      start = end + 1;
    }
    if (cut > 0)
      log::write(level, "on_result: " + program + ": " + std::to_string(cut) +
                            " more bytes of output not logged (only the first " +
                            std::to_string(kOutputLogged) + " are)");
  }
};

}  // namespace

// How a run ended: on its own, or ended by the worker and why.
enum class HookEnd { exited, killed_at_timeout, killed_by_stop, lost };

// One run as supervise() saw it: how it ended, waitpid's status, what it printed.
struct HookRun {
  HookEnd end = HookEnd::exited;
  int status = 0;
  HookOutput output;

  bool delivered() const {
    return end == HookEnd::exited && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  }
};

namespace {

// A started hook: its pid (the leader of its own process group) and its output pipe's read end.
struct SpawnedHook {
  pid_t pid = -1;
  int output_fd = -1;
};

// Starts `command` with `result_file` as its last argument, in a process group of its own, its
// stdout and stderr into one pipe. The started hook, or why it could not start.
std::variant<SpawnedHook, std::string> spawn_hook(const std::vector<std::string>& command,
                                                  const std::filesystem::path& result_file) {
  std::vector<std::string> args = command;
  args.push_back(result_file.string());
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  int pipe_fds[2];
  if (::pipe2(pipe_fds, O_CLOEXEC) != 0)
    return "cannot make a pipe for " + command.front() + ": " + std::strerror(errno);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDERR_FILENO);
  posix_spawnattr_t attributes;
  posix_spawnattr_init(&attributes);
  // A group of its own, so the kill reaches what the hook started too (a shell's children).
  posix_spawnattr_setpgroup(&attributes, 0);
  // magcald ignores SIGPIPE; the hook's pipelines expect the default.
  sigset_t defaults;
  sigemptyset(&defaults);
  sigaddset(&defaults, SIGPIPE);
  posix_spawnattr_setsigdefault(&attributes, &defaults);
  posix_spawnattr_setflags(&attributes, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGDEF);
  pid_t pid = -1;
  const int error = posix_spawn(&pid, argv[0], &actions, &attributes, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attributes);
  ::close(pipe_fds[1]);
  if (error) {
    ::close(pipe_fds[0]);
    return "cannot run " + command.front() + ": " + std::strerror(error);
  }
  return SpawnedHook{pid, pipe_fds[0]};
}

// Waits for the hook to exit, reading its output meanwhile, and kills its group at `timeout` or
// once `stopping()` says magcald stops. Closes the output pipe.
HookRun supervise(const SpawnedHook& hook, std::chrono::milliseconds timeout,
                  const std::function<bool()>& stopping) {
  ::fcntl(hook.output_fd, F_SETFL, O_NONBLOCK);
  HookRun run;
  bool output_open = true;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (true) {
    const pid_t done = waitpid(hook.pid, &run.status, WNOHANG);
    if (done == hook.pid) break;
    if (done < 0 && errno != EINTR) {
      run.end = HookEnd::lost;  // nothing to kill: its pid may be another process's by now
      break;
    }
    if (stopping()) run.end = HookEnd::killed_by_stop;
    if (run.end == HookEnd::exited && std::chrono::steady_clock::now() >= deadline)
      run.end = HookEnd::killed_at_timeout;
    if (run.end != HookEnd::exited) {
      ::kill(-hook.pid, SIGKILL);
      waitpid(hook.pid, &run.status, 0);
      break;
    }
    // Reading while it runs: a hook that prints more than the pipe holds would block forever.
    struct pollfd ready = {hook.output_fd, POLLIN, 0};
    ::poll(&ready, output_open ? 1 : 0, kPollMs);
    if (output_open) output_open = run.output.read_from(hook.output_fd);
  }
  // What is left in the pipe; a child the hook left running may hold it open, so no waiting.
  if (output_open) run.output.read_from(hook.output_fd);
  ::close(hook.output_fd);
  return run;
}

// The result_seq a run file is named for ("17.json" -> 17), or nullopt for any other name.
std::optional<std::uint64_t> run_file_seq(const std::string& name) {
  constexpr std::string_view kSuffix = ".json";
  if (name.size() <= kSuffix.size() ||
      name.compare(name.size() - kSuffix.size(), kSuffix.size(), kSuffix) != 0)
    return std::nullopt;
  std::uint64_t seq = 0;
  const char* end = name.data() + name.size() - kSuffix.size();
  const auto [stop, error] = std::from_chars(name.data(), end, seq);
  if (error != std::errc() || stop != end) return std::nullopt;
  return seq;
}

}  // namespace

// A run file left by a daemon that stopped mid-run (kill -9, power loss) belongs to no run, so
// it is removed; the notice says whether its result is still stored, since the file may be one
// nobody's run wrote or its result may since have been replaced by a newer one.
void clear_stale_hook_runs(const std::filesystem::path& state_dir,
                           const std::function<bool(std::uint64_t)>& result_stored) {
  const std::filesystem::path dir = state_dir / kRunDirectory;
  std::error_code error;
  if (!std::filesystem::is_directory(std::filesystem::symlink_status(dir, error))) return;
  // increment(error), not a range-for: its ++ throws on a read error.
  for (std::filesystem::directory_iterator it(dir, error), end; !error && it != end;
       it.increment(error)) {
    std::error_code entry_error;
    if (!it->is_regular_file(entry_error) || it->is_symlink(entry_error)) continue;
    if (!std::filesystem::remove(it->path(), entry_error)) continue;
    const std::string name = it->path().filename().string();
    const auto seq = run_file_seq(name);
    if (!seq) {
      log::notice("on_result: removed " + name + " from " + dir.string() +
                  ": it names no result (a run file is <result_seq>.json)");
    } else if (result_stored(*seq)) {
      log::notice("on_result: the hook's run for " + name +
                  " was cut by a stop of magcald; result " + std::to_string(*seq) +
                  " stays in /results");
    } else {
      log::notice("on_result: removed " + name + ": no result " + std::to_string(*seq) +
                  " is stored (none was made, or a newer one of its session replaced it)");
    }
  }
}

std::vector<std::string> parse_hook_command(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> words;
  for (std::string word; in >> word;) words.push_back(word);
  if (words.empty()) throw std::invalid_argument("expected a program path and its arguments");
  if (words.front().empty() || words.front()[0] != '/')
    throw std::invalid_argument("expected an absolute program path (no shell runs the hook)");
  const std::string& program = words.front();
  struct stat info {};
  if (::stat(program.c_str(), &info) != 0)
    throw std::invalid_argument("cannot run " + program + ": " + std::strerror(errno));
  if (!S_ISREG(info.st_mode))
    throw std::invalid_argument("cannot run " + program + ": not a regular file");
  // For root, X_OK holds when any execute bit is set, which is also when exec works for root.
  if (::access(program.c_str(), X_OK) != 0)
    throw std::invalid_argument("cannot run " + program + ": " + std::strerror(errno) +
                                " (not executable by uid " + std::to_string(::geteuid()) + ")");
  return words;
}

ResultHook::ResultHook(std::vector<std::string> command, std::chrono::milliseconds timeout,
                       std::filesystem::path state_dir)
    : command_(std::move(command)),
      timeout_(timeout),
      state_dir_(std::move(state_dir)),
      thread_([this] { worker(); }) {}

ResultHook::~ResultHook() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
    drop_queued("magcald stops");
  }
  wake_.notify_all();
  thread_.join();
}

void ResultHook::drop_queued(const std::string& why) {
  for (const Run& run : queue_) {
    ++figures_.unsent;
    log::warning("on_result: " + (state_dir_ / kRunDirectory / run.name).string() +
                 " not handed to the hook: " + why +
                 " (not retried; GET /results?since= serves the result while it is stored)");
  }
  queue_.clear();
}

bool ResultHook::stopping() {
  std::lock_guard lock(mutex_);
  return stopping_;
}

void ResultHook::submit(std::string name, std::string content) {
  {
    std::lock_guard lock(mutex_);
    if (command_.empty()) return;
    if (queue_.size() >= kMaxQueued) {
      ++figures_.dropped;
      log::warning("on_result: " + std::to_string(kMaxQueued) +
                   " results already wait for the hook; dropped " + name);
      return;
    }
    queue_.push_back(Run{std::move(name), std::move(content)});
  }
  wake_.notify_one();
}

ResultHookFigures ResultHook::figures() {
  std::lock_guard lock(mutex_);
  return figures_;
}

void ResultHook::reconfigure(std::vector<std::string> command, std::chrono::milliseconds timeout) {
  std::lock_guard lock(mutex_);
  command_ = std::move(command);
  timeout_ = timeout;
  if (command_.empty()) drop_queued("the reload removed the hook");
}

bool ResultHook::configured() {
  std::lock_guard lock(mutex_);
  return !command_.empty();
}

void ResultHook::worker() {
  while (true) {
    Run next;
    std::vector<std::string> command;
    std::chrono::milliseconds timeout{};
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping
      next = std::move(queue_.front());
      queue_.pop_front();
      ++figures_.runs;
      // A copy: a reload may change them while this run goes on.
      command = command_;
      timeout = timeout_;
    }
    run_once(next, command, timeout);
  }
}

void ResultHook::run_once(const Run& run, const std::vector<std::string>& command,
                          std::chrono::milliseconds timeout) {
  const storage::StatePath file(state_dir_, std::filesystem::path(kRunDirectory) / run.name);
  auto error = storage::make_directory(storage::StatePath(state_dir_, kRunDirectory));
  if (!error) error = storage::write_file_atomic(file, run.content);
  if (error) {
    log::warning("on_result: not run for " + run.name + ": " + *error);
    std::lock_guard lock(mutex_);
    ++figures_.failures;
    return;
  }
  spawn_and_wait(file.full(), command, timeout);
  // The file is the run's: a hook that keeps the result copies it.
  std::error_code ignored;
  std::filesystem::remove(file.full(), ignored);
}

void ResultHook::spawn_and_wait(const std::filesystem::path& result_file,
                                const std::vector<std::string>& command,
                                std::chrono::milliseconds timeout) {
  auto spawned = spawn_hook(command, result_file);
  if (const auto* error = std::get_if<std::string>(&spawned)) {
    log::warning("on_result: " + *error);
    std::lock_guard lock(mutex_);
    ++figures_.failures;
    return;
  }
  const HookRun run =
      supervise(std::get<SpawnedHook>(spawned), timeout, [this] { return stopping(); });
  record_outcome(run, command.front(), result_file, timeout);
}

void ResultHook::record_outcome(const HookRun& run, const std::string& program,
                                const std::filesystem::path& result_file,
                                std::chrono::milliseconds timeout) {
  run.output.write_to_log(run.delivered() ? LogLevel::info : LogLevel::warning, program);
  auto fail = [this](const std::string& message) {
    log::warning("on_result: " + message);
    std::lock_guard lock(mutex_);
    ++figures_.failures;
  };
  switch (run.end) {
    case HookEnd::exited:
      break;
    case HookEnd::lost:
      fail("lost track of " + program + " for " + result_file.string());
      return;
    case HookEnd::killed_by_stop: {
      log::warning("on_result: " + program + " killed by the stop of magcald for " +
                   result_file.string() +
                   " (not retried; GET /results?since= serves the result while it is stored)");
      std::lock_guard lock(mutex_);
      ++figures_.unsent;
      return;
    }
    case HookEnd::killed_at_timeout: {
      fail(program + " killed after " + std::to_string(timeout.count()) +
           " ms (on_result_timeout) for " + result_file.string());
      std::lock_guard lock(mutex_);
      ++figures_.timeouts;
      return;
    }
  }
  if (run.delivered()) {
    log::info("on_result: " + program + " took " + result_file.string());
    return;
  }
  const int status = run.status;
  fail(program +
       (WIFEXITED(status) ? " exited with status " + std::to_string(WEXITSTATUS(status))
                          : " died by signal " + std::to_string(WTERMSIG(status))) +
       " for " + result_file.string());
}

}  // namespace magcal::daemon
