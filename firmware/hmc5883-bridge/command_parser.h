// CommandParser: finds command frames (protocol/FORMAT.md, command.h) in the bytes the host
// sends. Fed one byte at a time from the UART; hands out the frames that byte completed. No I/O.
//
// Resync policy, as the host's decoders: on anything unexpected (not A5 5C, a wrong version or
// length) drop ONE byte and rescan the bytes held after it. A frame whose CRC does not match is
// handed on as such (the bridge NAKs it with the sequence and code as received), then dropped
// one byte at a time like the rest. The rescan after a bad-CRC frame may find a whole frame in
// the bytes held, with bytes behind it: so one byte can complete more than one frame, and a
// frame found takes only its own bytes, the rest are judged again.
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
  // Takes the next byte from the UART; then next() until it says false.
  void push(uint8_t byte);
  // True while the bytes held complete a frame; it is then in `out` and its bytes are gone.
  bool next(CommandFrame& out);

 private:
  enum Check : uint8_t { kIncomplete, kFrame, kBadCrc, kReject };
  Check check() const;
  void drop(uint8_t count);

  uint8_t held_[MAGCAL_COMMAND_MAX_SIZE];
  uint8_t size_ = 0;
};

}  // namespace bridge
