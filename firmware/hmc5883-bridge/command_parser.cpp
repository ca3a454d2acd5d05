#include "command_parser.h"

namespace bridge {
namespace {

const uint8_t kMinLength = 3;  // sequence and command, no arguments
const uint8_t kMaxLength = 3 + MAGCAL_CMD_MAX_ARGS;

}  // namespace

CommandParser::Check CommandParser::check() const {
  if (held_[0] != MAGCAL_FRAME_SYNC0) return kReject;
  if (size_ < 2) return kIncomplete;
  if (held_[1] != MAGCAL_COMMAND_SYNC1) return kReject;
  if (size_ < 3) return kIncomplete;
  if (held_[2] != MAGCAL_COMMAND_VERSION) return kReject;
  if (size_ < 4) return kIncomplete;
  const uint8_t length = held_[3];
  if (length < kMinLength || length > kMaxLength) return kReject;
  const uint8_t frame_size = static_cast<uint8_t>(4 + length + 2);
  if (size_ < frame_size) return kIncomplete;
  const uint16_t sent = static_cast<uint16_t>((held_[4 + length] << 8) | held_[5 + length]);
  return magcal_crc16_ccitt_false(held_ + 2, 2u + length) == sent ? kFrame : kBadCrc;
}

void CommandParser::drop_first() {
  for (uint8_t i = 1; i < size_; ++i) held_[i - 1] = held_[i];
  --size_;
}

bool CommandParser::feed(uint8_t byte, CommandFrame& out) {
  if (size_ == 0 && byte != MAGCAL_FRAME_SYNC0) return false;
  held_[size_++] = byte;
  while (size_ > 0) {
    const Check c = check();
    if (c == kIncomplete) return false;
    if (c == kFrame || c == kBadCrc) {
      out.sequence = static_cast<uint16_t>((held_[4] << 8) | held_[5]);
      out.command = held_[6];
      out.arg_count = static_cast<uint8_t>(held_[3] - kMinLength);
      for (uint8_t i = 0; i < out.arg_count; ++i) out.args[i] = held_[7 + i];
      out.crc_ok = c == kFrame;
      if (c == kFrame) {
        size_ = 0;
      } else {
        drop_first();  // rescan what follows the bad frame's first byte
      }
      return true;
    }
    drop_first();
  }
  return false;
}

}  // namespace bridge
