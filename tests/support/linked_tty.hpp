// A pseudo-tty reached through a symlink at a stable path, as udev's /dev/magcal-bridge or
// /dev/serial/by-id link reaches a USB adapter: the path stays while the tty behind it is
// unplugged and another plugged in.
#pragma once

#include <filesystem>
#include <memory>
#include <string_view>

#include "daemon_harness.hpp"
#include "temp_dir.hpp"

namespace magcal::testing {

class LinkedTty {
 public:
  // Plugged in: a fresh pty, linked at path() in a directory named after `prefix`.
  explicit LinkedTty(std::string_view prefix);

  // The stable path, what a reader is configured with.
  const std::filesystem::path& path() const { return link_; }
  // The tty plugged in now (after unplug(), the closed one until the next plug()).
  PtyPair& pty() { return *pty_; }

  // As udev on a remove event: the link goes first, then the tty. In that order, a retry through
  // the link never reaches the dead /dev/pts/N, which the next pty made (another test's, in a
  // parallel run) may take.
  void unplug();
  // A new pty, linked at the same path.
  void plug();

 private:
  TempDir dir_;
  std::filesystem::path link_;
  std::unique_ptr<PtyPair> pty_;
};

}  // namespace magcal::testing
