#include "process_run.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include "child_process.hpp"
#include "daemon_harness.hpp"
#include "text_files.hpp"

namespace magcal::testing {

namespace fs = std::filesystem;

pid_t spawn(const std::vector<std::string>& args, const fs::path& scratch) {
  const fs::path out = scratch / "stdout", err = scratch / "stderr";
  // argv is built before fork: the child of a threaded test may only call async-signal-safe
  // functions, and allocation is not one.
  std::vector<char*> argv;
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  require_main_thread("spawn " + args.at(0));
  const pid_t parent = getpid();
  const pid_t pid = fork();
  if (pid == 0) {
    die_with_parent(parent);
    const int o = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    const int e = open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
    dup2(o, 1);
    dup2(e, 2);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

RunResult finish(pid_t pid, const fs::path& scratch, std::chrono::milliseconds timeout) {
  int status = 0;
  const bool done = wait_until([&] { return waitpid(pid, &status, WNOHANG) == pid; }, timeout);
  if (!done) {
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
  }
  return {done ? exit_code(status) : -1, read_text(scratch / "stdout"),
          read_text(scratch / "stderr")};
}

RunResult run(const std::vector<std::string>& args, const fs::path& scratch,
              std::chrono::milliseconds timeout) {
  return finish(spawn(args, scratch), scratch, timeout);
}

int exit_code(int wait_status) {
  return WIFEXITED(wait_status) ? WEXITSTATUS(wait_status) : 128 + WTERMSIG(wait_status);
}

}  // namespace magcal::testing
