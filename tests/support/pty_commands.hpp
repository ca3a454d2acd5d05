// The command frames magcald wrote to a pseudo-tty, read from its device side as a bridge reads
// them. Header only: its users link the protocol library, which the support library does not.
#pragma once

#include <poll.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "daemon_harness.hpp"
#include "magcal/protocol/command.hpp"

namespace magcal::testing {

class PtyCommands {
 public:
  explicit PtyCommands(PtyPair& pty) : pty_(pty) {}

  // The frames written since the last call, read without waiting. One parser for every call,
  // so a frame split between two reads is still one frame.
  std::vector<protocol::CommandFrame> new_frames() {
    std::vector<protocol::CommandFrame> frames;
    struct pollfd ready {};
    ready.fd = pty_.master_fd();
    ready.events = POLLIN;
    while (::poll(&ready, 1, 0) == 1 && (ready.revents & POLLIN) != 0) {
      std::uint8_t buffer[256];
      const ssize_t n = ::read(pty_.master_fd(), buffer, sizeof buffer);
      if (n <= 0) break;
      parser_.feed(buffer, static_cast<std::size_t>(n), frames);
    }
    return frames;
  }

 private:
  PtyPair& pty_;
  protocol::CommandParser parser_;
};

}  // namespace magcal::testing
