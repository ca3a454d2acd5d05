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

void CommandParser::drop(uint8_t count) {
  for (uint8_t i = count; i < size_; ++i) held_[i - count] = held_[i];
  size_ = static_cast<uint8_t>(size_ - count);
}

void CommandParser::push(uint8_t byte) {
  if (size_ == 0 && byte != MAGCAL_FRAME_SYNC0) return;  // nothing held: wait for a sync byte
  if (size_ == sizeof held_) drop(1);  // next() was not called: never write past the buffer
  held_[size_++] = byte;
}

bool CommandParser::next(CommandFrame& out) {
  while (size_ > 0) {
    const Check c = check();
    if (c == kIncomplete) return false;
    if (c == kReject) {
      drop(1);
      continue;
    }
    out.sequence = static_cast<uint16_t>((held_[4] << 8) | held_[5]);
    out.command = held_[6];
    out.arg_count = static_cast<uint8_t>(held_[3] - kMinLength);
    for (uint8_t i = 0; i < out.arg_count; ++i) out.args[i] = held_[7 + i];
    out.crc_ok = c == kFrame;
    // A good frame takes its bytes; a bad one only its first, as its length is not to be
    // trusted. Either way what is held behind is judged again by the next call.
    drop(c == kFrame ? static_cast<uint8_t>(4 + held_[3] + 2) : 1);
    return true;
  }
  return false;
}

}  // namespace bridge
