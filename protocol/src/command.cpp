// Command encoding, the ack parser and the typed answers (command.hpp).
//
// Resync policy of AckParser: the bytes held are checked as the start of an ack frame after each
// new byte; on anything unexpected (not A5 5B, a wrong version or length, a bad CRC) the first
// held byte is dropped and the rest rescanned. A data frame starts A5 5A, so it costs one
// rejected byte and passes by.
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include "magcal/enum_names.hpp"
#include "magcal/protocol/command.hpp"

namespace magcal::protocol {
namespace {

// Shortest and longest ack length bytes (offset 3): command, sequence, status, payload.
constexpr std::size_t kMinAckLength = 4;
constexpr std::size_t kMaxAckLength = 4 + MAGCAL_ACK_MAX_PAYLOAD;

std::int16_t int16_be(const std::uint8_t* p) {
  return static_cast<std::int16_t>(static_cast<std::uint16_t>((p[0] << 8) | p[1]));
}

std::string hex(unsigned value) {
  char text[8];
  std::snprintf(text, sizeof text, "0x%02X", value & 0xFFu);
  return text;
}

}  // namespace

// The names of the acks' statuses and of the commands (enum_names.hpp); a code no row names is
// printed in hex.
constexpr EnumName<AckStatus> kAckStatusNames[] = {
    {AckStatus::ok, "OK"},
    {AckStatus::unknown_command, "UNKNOWN_COMMAND"},
    {AckStatus::malformed, "MALFORMED"},
    {AckStatus::bad_crc, "BAD_CRC"},
    {AckStatus::unsupported_value, "UNSUPPORTED_VALUE"},
    {AckStatus::not_supported, "NOT_SUPPORTED"},
    {AckStatus::no_sensor, "NO_SENSOR"},
    {AckStatus::sensor_error, "SENSOR_ERROR"}};
constexpr EnumName<std::uint8_t> kCommandNames[] = {
    {MAGCAL_CMD_IDENTIFY, "identify"},   {MAGCAL_CMD_SET_RATE, "set_rate"},
    {MAGCAL_CMD_SET_RANGE, "set_range"}, {MAGCAL_CMD_STREAM, "stream"},
    {MAGCAL_CMD_SELF_TEST, "self_test"}, {MAGCAL_CMD_RESET, "reset"}};

std::string to_string(AckStatus status) {
  if (const char* name = name_of(kAckStatusNames, status, nullptr)) return name;
  return "NAK_" + hex(static_cast<unsigned>(status));
}

std::string command_name(std::uint8_t code) {
  if (const char* name = name_of(kCommandNames, code, nullptr)) return name;
  return hex(code);
}

std::vector<std::uint8_t> encode_command(std::uint16_t sequence, Command command,
                                         std::initializer_list<std::uint8_t> args) {
  if (args.size() > MAGCAL_CMD_MAX_ARGS)
    throw std::invalid_argument("a command carries at most 4 argument bytes");
  std::vector<std::uint8_t> frame(MAGCAL_COMMAND_MAX_SIZE);
  const std::size_t size = magcal_command_encode(
      frame.data(), sequence, static_cast<std::uint8_t>(command), args.begin(), args.size());
  frame.resize(size);
  return frame;
}

void AckParser::feed(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out) {
  feed_bytes(data, size, out, nullptr);
}

void AckParser::feed(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out,
                     std::vector<std::uint8_t>& others) {
  feed_bytes(data, size, out, &others);
}

void AckParser::feed_bytes(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out,
                           std::vector<std::uint8_t>* others) {
  counters_.bytes_in += size;
  std::size_t i = 0;
  while (i < size) {
    if (held_size_ == 0) {  // nothing held: skip to the next possible sync byte
      const void* found = std::memchr(data + i, MAGCAL_FRAME_SYNC0, size - i);
      const std::size_t next =
          found == nullptr
              ? size
              : static_cast<std::size_t>(static_cast<const std::uint8_t*>(found) - data);
      if (others != nullptr) others->insert(others->end(), data + i, data + next);
      i = next;
      if (i == size) return;
    }
    push(data[i++], out, others);
  }
}

AckParser::Check AckParser::check_held() {
  const std::uint8_t* h = held_.data();
  const std::size_t n = held_size_;
  if (h[0] != MAGCAL_FRAME_SYNC0) return Check::reject;
  if (n < 2) return Check::incomplete;
  if (h[1] != MAGCAL_ACK_SYNC1) return Check::reject;
  if (n < 3) return Check::incomplete;
  if (h[2] != MAGCAL_COMMAND_VERSION) {
    ++counters_.bad_header;
    return Check::reject;
  }
  if (n < 4) return Check::incomplete;
  const std::size_t length = h[3];
  if (length < kMinAckLength || length > kMaxAckLength) {
    ++counters_.bad_header;
    return Check::reject;
  }
  const std::size_t frame_size = 4 + length + 2;
  if (n < frame_size) return Check::incomplete;
  const auto sent = static_cast<std::uint16_t>((h[4 + length] << 8) | h[5 + length]);
  if (magcal_crc16_ccitt_false(h + 2, 2 + length) != sent) {
    ++counters_.bad_crc;
    return Check::reject;
  }
  return Check::frame;
}

void AckParser::push(std::uint8_t byte, std::vector<Ack>& out, std::vector<std::uint8_t>* others) {
  held_[held_size_++] = byte;
  while (held_size_ > 0) {
    const Check check = check_held();
    if (check == Check::incomplete) return;
    if (check == Check::frame) {
      Ack ack;
      ack.sequence = static_cast<std::uint16_t>((held_[4] << 8) | held_[5]);
      ack.command = held_[6];
      ack.status = static_cast<AckStatus>(held_[7]);
      ack.payload_size = held_[3] - kMinAckLength;
      std::memcpy(ack.payload.data(), held_.data() + 8, ack.payload_size);
      out.push_back(ack);
      ++counters_.acks;
      // A frame found after a rejection may have bytes held behind it: they are judged again.
      const std::size_t frame_size = 4 + std::size_t{held_[3]} + 2;
      std::memmove(held_.data(), held_.data() + frame_size, held_size_ - frame_size);
      held_size_ -= frame_size;
      continue;
    }
    // Rejected: drop the first byte (it is not a reply's) and judge the rest again.
    if (others != nullptr) others->push_back(held_[0]);
    std::memmove(held_.data(), held_.data() + 1, held_size_ - 1);
    --held_size_;
  }
}

void CommandParser::feed(const std::uint8_t* data, std::size_t size,
                         std::vector<CommandFrame>& out) {
  constexpr std::size_t kMinLength = 3, kMaxLength = 3 + MAGCAL_CMD_MAX_ARGS;
  for (std::size_t i = 0; i < size; ++i) {
    if (held_size_ == 0 && data[i] != MAGCAL_FRAME_SYNC0) continue;
    held_[held_size_++] = data[i];
    while (held_size_ > 0) {
      const std::uint8_t* h = held_.data();
      const std::size_t n = held_size_;
      bool reject = h[0] != MAGCAL_FRAME_SYNC0 || (n >= 2 && h[1] != MAGCAL_COMMAND_SYNC1) ||
                    (n >= 3 && h[2] != MAGCAL_COMMAND_VERSION) ||
                    (n >= 4 && (h[3] < kMinLength || h[3] > kMaxLength));
      if (!reject) {
        if (n < 4 || n < 4u + h[3] + 2u) break;  // incomplete
        const std::size_t length = h[3];
        const auto sent = static_cast<std::uint16_t>((h[4 + length] << 8) | h[5 + length]);
        CommandFrame frame;
        frame.sequence = static_cast<std::uint16_t>((h[4] << 8) | h[5]);
        frame.command = h[6];
        frame.arg_count = length - kMinLength;
        std::memcpy(frame.args.data(), h + 7, frame.arg_count);
        frame.crc_ok = magcal_crc16_ccitt_false(h + 2, 2 + length) == sent;
        out.push_back(frame);
        if (frame.crc_ok) {
          // Found after a rejection, a frame may have bytes held behind it: they are judged
          // again (with version-1 sizes there are none, as a false header holds at most one
          // shortest command; the rescan does not count on that).
          const std::size_t frame_size = 4 + length + 2;
          std::memmove(held_.data(), held_.data() + frame_size, held_size_ - frame_size);
          held_size_ -= frame_size;
          continue;
        }
      }  // rejected, or a bad-CRC frame handed out: rescan past its first byte
      std::memmove(held_.data(), held_.data() + 1, held_size_ - 1);
      --held_size_;
    }
  }
}

std::optional<double> range_gauss(Chip chip, unsigned gain_code) {
  static constexpr std::array<double, 8> kHmc = {0.88, 1.3, 1.9, 2.5, 4.0, 4.7, 5.6, 8.1};
  static constexpr std::array<double, 2> kQmc = {2, 8};
  if (chip == Chip::hmc5883l) {
    if (gain_code < kHmc.size()) return kHmc[gain_code];
  } else if (gain_code < kQmc.size()) {
    return kQmc[gain_code];
  }
  return std::nullopt;
}

std::vector<unsigned> supported_rates_hz(Chip chip) {
  std::vector<unsigned> rates;
  for (unsigned rate_hz = 1; rate_hz <= 255; ++rate_hz)  // the set_rate argument is one byte
    if (magcal_rate_supported(chip_id(chip), rate_hz)) rates.push_back(rate_hz);
  return rates;
}

std::vector<unsigned> supported_gain_codes(Chip chip) {
  std::vector<unsigned> codes;
  for (unsigned code = 0; code <= 255; ++code)  // the set_range argument is one byte
    if (magcal_gain_supported(chip_id(chip), code)) codes.push_back(code);
  return codes;
}

std::string supported_rates_text(Chip chip) {
  std::string text;
  for (const unsigned rate_hz : supported_rates_hz(chip))
    text += (text.empty() ? "" : ", ") + std::to_string(rate_hz);
  return text;
}

std::string supported_gain_codes_text(Chip chip) {
  const std::vector<unsigned> codes = supported_gain_codes(chip);
  return codes.empty() ? "" : std::to_string(codes.front()) + ".." + std::to_string(codes.back());
}

std::optional<BridgeIdentity> parse_identity(const Ack& ack) {
  if (!ack.ok() || ack.command != MAGCAL_CMD_IDENTIFY ||
      ack.payload_size != MAGCAL_IDENTIFY_PAYLOAD)
    return std::nullopt;
  const std::uint8_t* p = ack.payload.data();
  BridgeIdentity id;
  id.firmware_major = p[0];
  id.firmware_minor = p[1];
  if (p[2] == MAGCAL_CHIP_HMC5883L) {
    id.chip = Chip::hmc5883l;
  } else if (p[2] == MAGCAL_CHIP_QMC5883L) {
    id.chip = Chip::qmc5883l;
  } else if (p[2] != MAGCAL_CHIP_NONE) {
    return std::nullopt;
  }
  id.chip_id_bytes = {p[3], p[4], p[5]};
  id.rate_hz = p[6];
  id.gain_code = p[7];
  id.streaming = (p[8] & MAGCAL_IDENTIFY_FLAG_STREAMING) != 0;
  return id;
}

std::optional<SelfTestReading> parse_self_test(const Ack& ack) {
  if (!ack.ok() || ack.command != MAGCAL_CMD_SELF_TEST ||
      ack.payload_size != MAGCAL_SELF_TEST_PAYLOAD)
    return std::nullopt;
  const std::uint8_t* p = ack.payload.data();
  if (p[0] > 7) return std::nullopt;  // not an HMC5883L gain code
  SelfTestReading reading;
  reading.gain_code = p[0];
  for (std::size_t axis = 0; axis < 3; ++axis) {
    reading.positive[axis] = int16_be(p + 1 + 2 * axis);
    reading.negative[axis] = int16_be(p + 7 + 2 * axis);
  }
  return reading;
}

SelfTestJudgement judge_self_test(const SelfTestReading& reading) {
  SelfTestJudgement judgement;
  magcal_hmc5883l_self_test_limits(reading.gain_code, &judgement.low, &judgement.high);
  static constexpr const char* kAxis[3] = {"x", "y", "z"};
  const int low = judgement.low, high = judgement.high;
  for (std::size_t axis = 0; axis < 3; ++axis) {
    const int pos = reading.positive[axis], neg = reading.negative[axis];
    if (pos < low || pos > high)
      judgement.reasons.push_back(std::string(kAxis[axis]) + " positive bias " +
                                  std::to_string(pos) + " counts outside " + std::to_string(low) +
                                  ".." + std::to_string(high));
    if (neg > -low || neg < -high)
      judgement.reasons.push_back(std::string(kAxis[axis]) + " negative bias " +
                                  std::to_string(neg) + " counts outside " + std::to_string(-high) +
                                  ".." + std::to_string(-low));
  }
  judgement.pass = judgement.reasons.empty();
  return judgement;
}

}  // namespace magcal::protocol
