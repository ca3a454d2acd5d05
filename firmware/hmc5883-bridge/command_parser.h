// CommandParser: finds command frames (protocol/FORMAT.md, command.h) in the bytes the host
// sends. Fed one byte at a time from the UART; says when a whole frame is there. No I/O.
//
// Resync policy, as the host's decoders: on anything unexpected (not A5 5C, a wrong version or
// length) drop ONE byte and rescan the bytes held after it. A frame whose CRC does not match is
// handed on as such (the bridge NAKs it with the sequence and code as received), then dropped
// one byte at a time like the rest.
#pragma once

#include <stdint.h>

#if __has_include("command.h")
#include "command.h"
#else
#include <magcal/protocol/command.h>
#endif

namespace bridge {

struct CommandFrame {
  uint16_t sequence;
  uint8_t command;
  uint8_t arg_count;
  uint8_t args[MAGCAL_CMD_MAX_ARGS];
  bool crc_ok;
};

class CommandParser {
 public:
  // True when `byte` completed a frame; it is then in `out`.
  bool feed(uint8_t byte, CommandFrame& out);

 private:
  enum Check : uint8_t { kIncomplete, kFrame, kBadCrc, kReject };
  Check check() const;
  void drop_first();

  uint8_t held_[MAGCAL_COMMAND_MAX_SIZE];
  uint8_t size_ = 0;
};

}  // namespace bridge
