// Commands to a bridge and the acks it answers with (command.h is the wire definition,
// protocol/FORMAT.md explains it). Standard C++ only, no I/O: the caller sends the bytes
// encode_command() gives and feeds everything the bridge sends to an AckParser, next to the
// sample decoder.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "magcal/protocol/command.h"
#include "magcal/protocol/decoder.hpp"

namespace magcal::protocol {

enum class Command : std::uint8_t {
  identify = MAGCAL_CMD_IDENTIFY,
  set_rate = MAGCAL_CMD_SET_RATE,
  set_range = MAGCAL_CMD_SET_RANGE,
  stream = MAGCAL_CMD_STREAM,
  self_test = MAGCAL_CMD_SELF_TEST,
  reset = MAGCAL_CMD_RESET,
};

// An ack's status byte: ok, or why the bridge refused (a NAK).
enum class AckStatus : std::uint8_t {
  ok = MAGCAL_ACK_OK,
  unknown_command = MAGCAL_NAK_UNKNOWN_COMMAND,
  malformed = MAGCAL_NAK_MALFORMED,
  bad_crc = MAGCAL_NAK_BAD_CRC,
  unsupported_value = MAGCAL_NAK_UNSUPPORTED_VALUE,
  not_supported = MAGCAL_NAK_NOT_SUPPORTED,
  no_sensor = MAGCAL_NAK_NO_SENSOR,
  sensor_error = MAGCAL_NAK_SENSOR_ERROR,
};

// "OK", "UNKNOWN_COMMAND", ..., or "NAK_0x.." for a status this host does not know.
std::string to_string(AckStatus status);
// "identify", "set_rate", ..., or "0x.." for an unknown code.
std::string command_name(std::uint8_t code);

// The bytes of one command frame; throws std::invalid_argument for more than
// MAGCAL_CMD_MAX_ARGS argument bytes.
std::vector<std::uint8_t> encode_command(std::uint16_t sequence, Command command,
                                         std::initializer_list<std::uint8_t> args = {});

// One CRC-valid ack or NAK frame.
struct Ack {
  std::uint16_t sequence = 0;  // the command's
  std::uint8_t command = 0;    // the command's code as the bridge saw it
  AckStatus status = AckStatus::ok;
  std::array<std::uint8_t, MAGCAL_ACK_MAX_PAYLOAD> payload{};
  std::size_t payload_size = 0;
  bool ok() const { return status == AckStatus::ok; }
};

struct AckCounters {
  std::uint64_t bytes_in = 0;    // bytes fed in (data frames included)
  std::uint64_t acks = 0;        // CRC-valid ack/NAK frames handed out
  std::uint64_t bad_crc = 0;     // ack frames whose CRC did not match
  std::uint64_t bad_header = 0;  // ack sync with a wrong version or length
};

// Finds ack frames in the bridge's byte stream, fed in chunks of any size; every other byte
// (data frames, heartbeats, noise) passes by. Resync as the data decoder's: on anything
// unexpected drop ONE byte and rescan, never skip a claimed length.
class AckParser {
 public:
  // Appends every complete, CRC-valid ack to `out`. Never throws for bad bytes.
  void feed(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out);
  // The same, and appends every byte that is not part of an ack to `others`, in stream order:
  // the stream for the sample decoder without the replies. A byte that may begin an ack is
  // held until the frame completes or is rejected, so `others` lags by at most one ack frame.
  void feed(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out,
            std::vector<std::uint8_t>& others);
  // The bytes held as the possible start of an ack, not yet in `others`: a caller that stops
  // taking `others` hands these on first, as they may end a data frame.
  std::span<const std::uint8_t> held() const { return {held_.data(), held_size_}; }
  const AckCounters& counters() const { return counters_; }

 private:
  enum class Check { incomplete, frame, reject };
  Check check_held();  // judges held_[0..held_size_) as the start of an ack frame
  void feed_bytes(const std::uint8_t* data, std::size_t size, std::vector<Ack>& out,
                  std::vector<std::uint8_t>* others);
  void push(std::uint8_t byte, std::vector<Ack>& out, std::vector<std::uint8_t>* others);

  AckCounters counters_;
  std::array<std::uint8_t, MAGCAL_ACK_MAX_SIZE> held_{};
  std::size_t held_size_ = 0;
};

// One command frame as the bridge sees it (the simulator's side of the line).
struct CommandFrame {
  std::uint16_t sequence = 0;
  std::uint8_t command = 0;
  std::array<std::uint8_t, MAGCAL_CMD_MAX_ARGS> args{};
  std::size_t arg_count = 0;
  bool crc_ok = true;  // false: NAK it BAD_CRC with the sequence and code as received
};

// Finds command frames in what the host sends, with the same resync policy as AckParser; a
// frame whose CRC fails is handed out once with crc_ok false, then rescanned past its first byte.
// A frame found takes only its own bytes: what is held behind it is judged again.
class CommandParser {
 public:
  void feed(const std::uint8_t* data, std::size_t size, std::vector<CommandFrame>& out);

 private:
  std::array<std::uint8_t, MAGCAL_COMMAND_MAX_SIZE> held_{};
  std::size_t held_size_ = 0;
};

// Full scale of a gain code in gauss (datasheets: HMC5883L CRB "Sensor Field Range"
// 0.88 .. 8.1 Ga; QMC5883L RNG 2 G, 8 G); nullopt for a code the chip does not have.
std::optional<double> range_gauss(Chip chip, unsigned gain_code);

// What the chip can be set to, from command.h's tables (magcal_rate_supported,
// magcal_gain_supported), in increasing order: so no second list of them exists.
std::vector<unsigned> supported_rates_hz(Chip chip);
std::vector<unsigned> supported_gain_codes(Chip chip);
// The same as a message says them: "15, 30, 75, 160"; gain codes as "0..7" (they are
// contiguous from 0).
std::string supported_rates_text(Chip chip);
std::string supported_gain_codes_text(Chip chip);

// identify's answer.
struct BridgeIdentity {
  unsigned firmware_major = 0, firmware_minor = 0;
  std::optional<Chip> chip;  // nullopt: the bridge has no sensor
  std::array<std::uint8_t, 3> chip_id_bytes{};
  unsigned rate_hz = 0;
  unsigned gain_code = 0;
  bool streaming = false;
};
// nullopt unless `ack` is an OK identify ack with a payload of the right size.
std::optional<BridgeIdentity> parse_identity(const Ack& ack);

// self_test's answer: counts per axis in x, y, z order at `gain_code`.
struct SelfTestReading {
  unsigned gain_code = 0;
  std::array<std::int16_t, 3> positive{};  // positive bias
  std::array<std::int16_t, 3> negative{};  // negative bias
};
std::optional<SelfTestReading> parse_self_test(const Ack& ack);

// An HMC5883L self-test judged by the datasheet limits (command.h): every axis within
// [low, high] under positive bias and within [-high, -low] under negative bias.
struct SelfTestJudgement {
  bool pass = false;
  std::int16_t low = 0, high = 0;    // counts at the reading's gain
  std::vector<std::string> reasons;  // one per axis and bias out of its limits
};
SelfTestJudgement judge_self_test(const SelfTestReading& reading);

}  // namespace magcal::protocol
