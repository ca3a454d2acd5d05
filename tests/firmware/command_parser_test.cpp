// The bridge's command parser (firmware/hmc5883-bridge/command_parser.cpp) compiled for the
// host: the frames it finds, fed one byte at a time as the UART hands them, are the frames the
// host's CommandParser (protocol/) finds in the same bytes.
#include <gtest/gtest.h>

#include <cstdint>
#include <random>
#include <vector>

#include "command_parser.h"
#include "magcal/protocol/command.hpp"

namespace {

using Bytes = std::vector<std::uint8_t>;

Bytes concat(std::initializer_list<Bytes> parts) {
  Bytes all;
  for (const Bytes& p : parts) all.insert(all.end(), p.begin(), p.end());
  return all;
}

// The bridge's view (read_commands() in the sketch): one byte at a time, the frames taken as
// each byte completes them.
std::vector<bridge::CommandFrame> bridge_frames(const Bytes& bytes) {
  bridge::CommandParser parser;
  std::vector<bridge::CommandFrame> out;
  for (std::uint8_t b : bytes) {
    parser.push(b);
    bridge::CommandFrame frame{};
    while (parser.next(frame)) out.push_back(frame);
  }
  return out;
}

std::vector<magcal::protocol::CommandFrame> host_frames(const Bytes& bytes) {
  magcal::protocol::CommandParser parser;
  std::vector<magcal::protocol::CommandFrame> out;
  parser.feed(bytes.data(), bytes.size(), out);
  return out;
}

void expect_same_frames(const Bytes& bytes) {
  const auto bridge = bridge_frames(bytes);
  const auto host = host_frames(bytes);
  ASSERT_EQ(bridge.size(), host.size());
  for (std::size_t i = 0; i < host.size(); ++i) {
    SCOPED_TRACE(::testing::Message() << "frame " << i);
    EXPECT_EQ(bridge[i].sequence, host[i].sequence);
    EXPECT_EQ(bridge[i].command, host[i].command);
    EXPECT_EQ(bridge[i].crc_ok, host[i].crc_ok);
    ASSERT_EQ(bridge[i].arg_count, host[i].arg_count);
    for (std::size_t a = 0; a < host[i].arg_count; ++a)
      EXPECT_EQ(bridge[i].args[a], host[i].args[a]);
  }
}

const Bytes kIdentify = magcal::protocol::encode_command(1, magcal::protocol::Command::identify);
const Bytes kSetRate160 =
    magcal::protocol::encode_command(2, magcal::protocol::Command::set_rate, {160});

// A false header claiming four argument bytes holds all of an identify before its CRC fails; the
// bridge NAKs it BAD_CRC and rescans. Both commands behind it are answered: the identify with
// the byte that completes it (the host waits for that ack before it sends more), and the set-rate
// after it, whose first byte was held behind the identify.
TEST(BridgeCommandParser, CommandsHeldBehindAFalseHeaderAllComeOutWhenComplete) {
  for (std::uint8_t length = 3; length <= 3 + MAGCAL_CMD_MAX_ARGS; ++length) {
    SCOPED_TRACE(::testing::Message() << "length " << unsigned{length});
    const Bytes false_header = {0xA5, 0x5C, 0x01, length};
    const auto alone = bridge_frames(concat({false_header, kIdentify}));
    ASSERT_EQ(alone.size(), 2u);
    EXPECT_FALSE(alone[0].crc_ok);
    EXPECT_TRUE(alone[1].crc_ok);
    EXPECT_EQ(alone[1].command, MAGCAL_CMD_IDENTIFY);

    const auto both = bridge_frames(concat({false_header, kIdentify, kSetRate160}));
    ASSERT_EQ(both.size(), 3u);
    EXPECT_EQ(both[1].command, MAGCAL_CMD_IDENTIFY);
    EXPECT_TRUE(both[2].crc_ok);
    EXPECT_EQ(both[2].command, MAGCAL_CMD_SET_RATE);
    expect_same_frames(concat({false_header, kIdentify, kSetRate160}));
  }
}

// Commands among noise, stray sync bytes and damaged commands, in random order: the bridge finds
// what the host's parser finds.
TEST(BridgeCommandParser, FindsTheFramesTheHostsParserFinds) {
  std::mt19937 rng(29);
  const std::vector<Bytes> pieces = {
      kIdentify,         kSetRate160,        {0xA5},
      {0xA5, 0x5C},      {0xA5, 0x5C, 0x01}, {0xA5, 0x5C, 0x01, 0x07},
      {0x00, 0x5C, 0xFF}};
  for (int round = 0; round < 200; ++round) {
    Bytes stream;
    for (int k = 0; k < 12; ++k) {
      Bytes piece = pieces[rng() % pieces.size()];
      if (rng() % 8 == 0)
        piece[rng() % piece.size()] ^= static_cast<std::uint8_t>(1u << (rng() % 8));
      stream.insert(stream.end(), piece.begin(), piece.end());
    }
    SCOPED_TRACE(::testing::Message() << "round " << round);
    expect_same_frames(stream);
  }
}

}  // namespace
