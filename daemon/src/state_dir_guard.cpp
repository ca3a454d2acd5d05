#include "state_dir_guard.hpp"

#include <fcntl.h>
#include <pwd.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <optional>

#include "storage.hpp"

namespace magcal::daemon {

namespace {

constexpr const char* kLockName = "magcald.lock";

// Why `info` (the state dir) must not be used, or "" when only this user (or root) can write it.
// Another user who can write it can plant a symlink where we are about to write.
std::string foreign_writer(const struct stat& info) {
  const uid_t self = ::geteuid();
  if (info.st_uid != self && info.st_uid != 0)
    return "it is owned by uid " + std::to_string(info.st_uid) + ", not by this user (uid " +
           std::to_string(self) + ")";
  const bool sticky = (info.st_mode & S_ISVTX) != 0;
  if ((info.st_mode & S_IWOTH) != 0 && !(sticky && info.st_uid == self)) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(info.st_mode & 07777));
    return std::string("it is writable by every user (mode ") + mode + ")";
  }
  return {};
}

// What to run so that `state_dir` (as `info` found it) is this user's alone.
std::string ownership_fix(const struct stat& info, const std::filesystem::path& state_dir) {
  const uid_t self = ::geteuid();
  if (info.st_uid != self && info.st_uid != 0)
    return "give it to this user: chown -R " + std::to_string(self) + ":" +
           std::to_string(::getegid()) + " " + state_dir.string();
  return "take the other users' write access away: chmod o-w " + state_dir.string();
}

// "uid 65534 (nobody)": the user as a person running magcald knows it.
std::string this_user() {
  const uid_t self = ::geteuid();
  std::string text = "uid " + std::to_string(self);
  struct passwd entry {};
  struct passwd* found = nullptr;
  char buffer[1024];
  if (::getpwuid_r(self, &entry, buffer, sizeof buffer, &found) == 0 && found != nullptr)
    text += std::string(" (") + found->pw_name + ")";
  return text;
}

// What denies a write for good, not for a while as a full disk does (storage goes on in memory
// through that and writes once the disk takes it again).
bool write_denied(int error) {
  return error == EACCES || error == EPERM || error == EROFS;
}

// The errno that keeps this user from writing the directory `dir_fd`, or nullopt when it can:
// a file created and removed, since the mode bits do not say (root, ACLs, a read-only mount).
// Called with the lock held, so no other magcald probes the same name meanwhile; one left by a
// magcald killed between the two calls is removed first.
std::optional<int> write_probe_error(int dir_fd) {
  constexpr const char* kProbeName = "magcald.probe";
  for (int attempt = 0; attempt < 2; ++attempt) {
    const int fd =
        ::openat(dir_fd, kProbeName,
                 O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0600);
    if (fd >= 0) {
      ::close(fd);
      if (::unlinkat(dir_fd, kProbeName, 0) == 0) return std::nullopt;
      const int error = errno;
      return write_denied(error) ? std::optional<int>(error) : std::nullopt;
    }
    const int error = errno;
    if (error != EEXIST || ::unlinkat(dir_fd, kProbeName, 0) != 0)
      return write_denied(error) ? std::optional<int>(error) : std::nullopt;
  }
  return std::nullopt;
}

// The refusal of a state dir this user cannot write: `dir` (the state dir or its sessions/, as
// `info` found it) refused `what` with `error`. Run anyway, its sessions would live in memory
// only and be lost at the next restart.
std::string not_writable(const std::filesystem::path& state_dir, const std::filesystem::path& dir,
                         const struct stat& info, const std::string& what, int error) {
  const std::string head = "refusing state dir " + state_dir.string() + ": ";
  const std::string cause = what + ": " + std::strerror(error);
  const std::string tail = "; sessions would be kept in memory only and lost at the next restart";
  if (error == EROFS)
    return head + dir.string() + " is on a read-only file system (" + cause + ")" + tail +
           ". Remount it read-write, or name another with --state-dir";
  const uid_t self = ::geteuid();
  const std::string fix =
      info.st_uid == self
          ? "chmod u+rwx " + dir.string()
          : "chown -R " + std::to_string(self) + ":" + std::to_string(::getegid()) + " " +
                state_dir.string() +
                " (the packaged unit's StateDirectory= does this itself at each start)";
  return head + dir.string() + " is not writable by " + this_user() + " (" + cause + ")" + tail +
         ". Make " + state_dir.string() + " a directory this user (uid " + std::to_string(self) +
         ") can open and write: " + fix + ", or name another with --state-dir";
}

// Why this user cannot use the state dir (`dir_fd`, as `info` found it) and its sessions/ for
// writing, or nullopt. sessions/ is checked too: one left by another user (root) would hide
// the sessions in it (not loaded, their ids given again) and take no new one.
std::optional<std::string> writability_problem(const std::filesystem::path& state_dir, int dir_fd,
                                               const struct stat& info) {
  if (const auto error = write_probe_error(dir_fd))
    return not_writable(state_dir, state_dir, info, "cannot create a file in it", *error);
  const std::filesystem::path sessions = state_dir / "sessions";
  const int sessions_fd =
      ::openat(dir_fd, "sessions", O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (sessions_fd < 0) {
    const int error = errno;
    struct stat entry {};
    // Missing: load() makes it. Anything else but a refusal (a symlink, a file) is load()'s to
    // report, as before.
    if (!write_denied(error) || ::fstatat(dir_fd, "sessions", &entry, AT_SYMLINK_NOFOLLOW) != 0)
      return std::nullopt;
    return not_writable(state_dir, sessions, entry, "cannot open it", error);
  }
  std::optional<std::string> problem;
  struct stat entry {};
  if (::fstat(sessions_fd, &entry) == 0) {
    if (const auto error = write_probe_error(sessions_fd))
      problem = not_writable(state_dir, sessions, entry, "cannot create a file in it", *error);
  }
  ::close(sessions_fd);
  return problem;
}

}  // namespace

StateDirGuard::StateDirGuard(const std::filesystem::path& state_dir) {
  // Unlocked, a second magcald could share the dir (the same ids, one samples.csv for two
  // streams), or take the lock later and take this one's live session for a dead one's.
  const std::string fix = "; without its lock a second magcald could write into it too. Make " +
                          state_dir.string() + " a directory this user (uid " +
                          std::to_string(::geteuid()) + ") can open and write, or name another " +
                          "with --state-dir";
  if (auto error = storage::make_directory({state_dir, ""})) {
    message_ = "refusing state dir " + state_dir.string() + ": " + *error + fix;
    return;
  }
  const int dir_fd = ::open(state_dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd < 0) {
    message_ = "refusing state dir " + state_dir.string() +
               ": cannot open it: " + std::strerror(errno) + fix;
    return;
  }
  struct stat info {};
  if (::fstat(dir_fd, &info) != 0) {
    message_ = "cannot stat " + state_dir.string() + ": " + std::strerror(errno);
    ::close(dir_fd);
    return;
  }
  if (const std::string why = foreign_writer(info); !why.empty()) {
    outcome_ = Outcome::refused;
    message_ = "refusing state dir " + state_dir.string() + ": " + why +
               "; another user could plant files in it; " + ownership_fix(info, state_dir);
    ::close(dir_fd);
    return;
  }
  // Read-only: a file held open for writing would stop the dir's file system being remounted
  // read-only under us (EBUSY), and flock needs no write access. O_NONBLOCK: a FIFO planted as
  // the lock must not block open() until a writer comes.
  fd_ = ::openat(dir_fd, kLockName, O_RDONLY | O_CREAT | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0644);
  const int open_error = errno;
  const std::string lock_path = (state_dir / kLockName).string();
  // A lock that is not a regular file (a directory, a symlink, a FIFO) cannot be held, so a
  // second daemon could not be kept out: refused, not run unlocked.
  const std::string not_regular =
      "refusing state dir " + state_dir.string() + ": " + lock_path +
      " is not a regular file, so it cannot lock the dir against a second magcald; remove it";
  // No lock there (or none this user can see): the dir refused the new file, so there is no
  // lock to remove or make readable.
  struct stat lock_entry {};
  const bool lock_unseen =
      fd_ < 0 && ::fstatat(dir_fd, kLockName, &lock_entry, AT_SYMLINK_NOFOLLOW) != 0;
  if (fd_ < 0) {
    if (lock_unseen && write_denied(open_error)) {
      message_ = not_writable(state_dir, state_dir, info, "cannot create " + lock_path, open_error);
    } else if (open_error == EISDIR || open_error == ELOOP) {
      outcome_ = Outcome::refused;
      message_ = not_regular;
    } else {
      message_ = "refusing state dir " + state_dir.string() + ": cannot open " + lock_path + ": " +
                 std::strerror(open_error) +
                 ", so it cannot lock the dir against a second magcald; remove it (magcald "
                 "makes it anew) or make it readable by this user (uid " +
                 std::to_string(::geteuid()) + ")";
    }
    ::close(dir_fd);
    return;
  }
  struct stat lock_info {};
  if (::fstat(fd_, &lock_info) != 0 || !S_ISREG(lock_info.st_mode)) {
    outcome_ = Outcome::refused;
    message_ = not_regular;
    ::close(fd_);
    fd_ = -1;
    ::close(dir_fd);
    return;
  }
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int lock_error = errno;
    if (lock_error == EWOULDBLOCK) {
      outcome_ = Outcome::in_use;
      char text[32] = {};
      const ssize_t n = ::pread(fd_, text, sizeof text - 1, 0);
      std::string holder;
      for (ssize_t i = 0; i < n && text[i] >= '0' && text[i] <= '9'; ++i) holder += text[i];
      message_ = "state dir is in use by another magcald" +
                 (holder.empty() ? std::string() : " (pid " + holder + ")") + "; " + lock_path +
                 " is locked";
    } else {
      message_ = "refusing state dir " + state_dir.string() + ": cannot lock " + lock_path + ": " +
                 std::strerror(lock_error) + ", so a second magcald could not be kept out";
    }
    ::close(fd_);
    fd_ = -1;
    ::close(dir_fd);
    return;
  }
  if (auto why = writability_problem(state_dir, dir_fd, info)) {
    message_ = std::move(*why);
    ::close(fd_);
    fd_ = -1;
    ::close(dir_fd);
    return;
  }
  // The holder's pid, for the message a second daemon prints (the lock itself is the flock).
  // On a failure the lock holds all the same; only the holder's name is missing.
  const std::string pid = std::to_string(::getpid()) + "\n";
  const int writer =
      ::openat(dir_fd, kLockName, O_WRONLY | O_TRUNC | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC);
  if (writer >= 0) {
    (void)!::write(writer, pid.data(), pid.size());
    ::close(writer);
  }
  ::close(dir_fd);
  outcome_ = Outcome::locked;
}

StateDirGuard::~StateDirGuard() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace magcal::daemon
