// What every child a harness starts shares: it dies with the test process. A test that aborts
// (an ASan report, a crash, kill -9 of the test binary) runs no destructor, so without this the
// daemon, simulator or tool it started would keep running, holding ports and state dirs.
#pragma once

#include <signal.h>
#include <sys/prctl.h>
#include <sys/types.h>
#include <unistd.h>

#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace magcal::testing {

// In the parent, before fork(). The kernel sends the parent-death signal when the THREAD that
// forked exits, not the process: a child forked from a short-lived thread would be killed when
// that thread ends, so harnesses fork from the test's main thread only.
inline void require_main_thread(const std::string& who) {
  if (::gettid() != ::getpid())
    throw std::logic_error(who + ": start children from the test's main thread only");
}

// In the child, between fork and exec (async-signal-safe calls only). `parent` is getpid() read
// before fork: if the test died before prctl took effect, the child was already handed to
// another parent and goes at once.
inline void die_with_parent(pid_t parent) {
  if (::prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || ::getppid() != parent) ::_exit(127);
}

// True when `pid` no longer runs: no such process, or a zombie not reaped yet (a test's orphan
// is reaped by whatever adopted it, which in a container may be nobody).
inline bool process_gone(pid_t pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text;
  if (!std::getline(stat, text)) return true;
  // The state follows the ")" that ends the command name (which may itself hold one).
  const auto close_paren = text.rfind(')');
  if (close_paren == std::string::npos || close_paren + 2 >= text.size()) return true;
  const char state = text[close_paren + 2];
  return state == 'Z' || state == 'X';
}

// The unprivileged user permission tests run as (CI runs as root), and a command prefix that runs
// a child as that uid and gid with no groups. A change of uid clears the parent-death signal;
// --pdeathsig=keep sets it again after the change.
constexpr uid_t kNobody = 65534;
inline const std::vector<std::string> kAsNobody = {
    "/usr/bin/setpriv", "--pdeathsig=keep", "--reuid=65534", "--regid=65534", "--clear-groups"};

}  // namespace magcal::testing
