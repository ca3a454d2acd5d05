// The state dir's guard, held for the daemon's lifetime: it refuses a dir that other users
// could plant files or symlinks in, and holds an flock on "<state dir>/magcald.lock" so a
// second magcald on the same dir cannot rewrite the first one's live session.
#pragma once

#include <sys/types.h>
#include <filesystem>
#include <string>

namespace magcal::daemon {

class StateDirGuard {
 public:
  enum class Outcome {
    locked,       // ours for the process lifetime
    unavailable,  // the dir cannot be made, opened or written (nor its sessions/), or its lock
                  // opened or flock'd
    refused,      // another user controls the dir, or its lock is not a regular file
    in_use,       // another process holds the lock
  };

  // Creates the dir if missing, checks who can write it, takes the lock, then checks that this
  // user can write the dir and its sessions/ (a file created and removed in each).
  explicit StateDirGuard(const std::filesystem::path& state_dir);
  ~StateDirGuard();
  StateDirGuard(const StateDirGuard&) = delete;
  StateDirGuard& operator=(const StateDirGuard&) = delete;

  Outcome outcome() const { return outcome_; }
  // Why, for every outcome but `locked` (names the holder's pid when it wrote one), and for
  // `unavailable` and `refused` what to fix. No outcome but `locked` may use the dir.
  const std::string& message() const { return message_; }

 private:
  int fd_ = -1;  // the lock file; closing it releases the flock
  Outcome outcome_ = Outcome::unavailable;
  std::string message_;
};

}  // namespace magcal::daemon
