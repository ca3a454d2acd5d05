#include "state_dir_guard.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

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
  if (fd_ < 0) {
    if (open_error == EISDIR || open_error == ELOOP) {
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
