// Commands and acks (command.h, command.hpp): golden bytes for every command and every ack
// status, the ack parser's resync and chunking, and the self-test limits of the datasheet.
#include <gtest/gtest.h>

#include <random>

#include "decode_helpers.hpp"
#include "magcal/protocol/command.hpp"

namespace magcal::protocol::testing {
namespace {

// Golden frames; the CRCs were computed by an independent script (CRC-16/CCITT-FALSE over
// version .. last payload byte), not by command.h.
const Bytes kIdentify = {0xA5, 0x5C, 0x01, 0x03, 0x00, 0x01, 0x01, 0x03, 0x91};
const Bytes kSetRate160 = {0xA5, 0x5C, 0x01, 0x04, 0x00, 0x02, 0x02, 0xA0, 0x7F, 0x5E};
const Bytes kSetRange5 = {0xA5, 0x5C, 0x01, 0x04, 0x00, 0x03, 0x03, 0x05, 0x9E, 0x10};
const Bytes kStreamOn = {0xA5, 0x5C, 0x01, 0x04, 0x00, 0x04, 0x04, 0x01, 0xC2, 0x93};
const Bytes kStreamOff = {0xA5, 0x5C, 0x01, 0x04, 0x00, 0x05, 0x04, 0x00, 0xE5, 0x82};
const Bytes kSelfTest = {0xA5, 0x5C, 0x01, 0x03, 0x00, 0x06, 0x05, 0xDA, 0x82};
const Bytes kReset = {0xA5, 0x5C, 0x01, 0x03, 0x01, 0x07, 0x06, 0xEE, 0xE0};

// identify: firmware 1.0, HMC5883L "H43", 75 Hz, gain 1, streaming.
const Bytes kAckIdentify = {0xA5, 0x5B, 0x01, 0x0D, 0x00, 0x01, 0x01, 0x00, 0x01, 0x00,
                            0x00, 0x48, 0x34, 0x33, 0x4B, 0x01, 0x01, 0x26, 0x4C};
const Bytes kAckRate = {0xA5, 0x5B, 0x01, 0x05, 0x00, 0x02, 0x02, 0x00, 0xA0, 0x3C, 0x4C};
const Bytes kAckRange = {0xA5, 0x5B, 0x01, 0x05, 0x00, 0x03, 0x03, 0x00, 0x05, 0x98, 0x87};
const Bytes kAckStreamOn = {0xA5, 0x5B, 0x01, 0x05, 0x00, 0x04, 0x04, 0x00, 0x01, 0x0C, 0xBE};
const Bytes kAckStreamOff = {0xA5, 0x5B, 0x01, 0x05, 0x00, 0x05, 0x04, 0x00, 0x00, 0x6A, 0x2B};
// self-test at gain 5: +452 +451 +421 / -452 -450 -421.
const Bytes kAckSelfTest = {0xA5, 0x5B, 0x01, 0x11, 0x00, 0x06, 0x05, 0x00, 0x05, 0x01, 0xC4, 0x01,
                            0xC3, 0x01, 0xA5, 0xFE, 0x3C, 0xFE, 0x3E, 0xFE, 0x5B, 0xB2, 0xEE};
const Bytes kAckReset = {0xA5, 0x5B, 0x01, 0x04, 0x01, 0x07, 0x06, 0x00, 0x9B, 0x34};
// NAKs: (sequence, command, status) -> bytes.
struct NakCase {
  std::uint16_t sequence;
  std::uint8_t command;
  AckStatus status;
  Bytes bytes;
};
const std::vector<NakCase> kNaks = {
    {9,
     0x7E,
     AckStatus::unknown_command,
     {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x09, 0x7E, 0x01, 0x67, 0x50}},
    {8, 0x02, AckStatus::malformed, {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x08, 0x02, 0x02, 0x2D, 0x37}},
    {10, 0x01, AckStatus::bad_crc, {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x0A, 0x01, 0x03, 0x06, 0x25}},
    {2,
     0x02,
     AckStatus::unsupported_value,
     {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x02, 0x02, 0x04, 0x8A, 0x30}},
    {6,
     0x05,
     AckStatus::not_supported,
     {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x06, 0x05, 0x05, 0xDF, 0x46}},
    {11, 0x05, AckStatus::no_sensor, {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x0B, 0x05, 0x06, 0xAD, 0x74}},
    {12,
     0x05,
     AckStatus::sensor_error,
     {0xA5, 0x5B, 0x01, 0x04, 0x00, 0x0C, 0x05, 0x07, 0x38, 0xC5}},
};

Bytes ack_bytes(std::uint16_t sequence, std::uint8_t command, std::uint8_t status,
                const Bytes& payload = {}) {
  Bytes out(MAGCAL_ACK_MAX_SIZE);
  out.resize(
      magcal_ack_encode(out.data(), sequence, command, status, payload.data(), payload.size()));
  return out;
}

std::vector<Ack> parse(const Bytes& bytes, AckParser& parser) {
  std::vector<Ack> out;
  parser.feed(bytes.data(), bytes.size(), out);
  return out;
}

std::vector<Ack> parse(const Bytes& bytes) {
  AckParser parser;
  return parse(bytes, parser);
}

// What `parser` splits `bytes` into: the acks, and the other bytes it hands on. Fed in one call
// or byte by byte, as a serial read may cut the stream anywhere.
struct Split {
  std::vector<Ack> acks;
  Bytes others;
};

Split split(const Bytes& bytes, AckParser& parser, bool bytewise) {
  Split out;
  if (bytewise) {
    for (std::uint8_t b : bytes) parser.feed(&b, 1, out.acks, out.others);
  } else {
    parser.feed(bytes.data(), bytes.size(), out.acks, out.others);
  }
  return out;
}

TEST(CommandEncoder, MatchesGoldenFrames) {
  EXPECT_EQ(encode_command(1, Command::identify), kIdentify);
  EXPECT_EQ(encode_command(2, Command::set_rate, {160}), kSetRate160);
  EXPECT_EQ(encode_command(3, Command::set_range, {5}), kSetRange5);
  EXPECT_EQ(encode_command(4, Command::stream, {1}), kStreamOn);
  EXPECT_EQ(encode_command(5, Command::stream, {0}), kStreamOff);
  EXPECT_EQ(encode_command(6, Command::self_test), kSelfTest);
  EXPECT_EQ(encode_command(0x0107, Command::reset), kReset);
  EXPECT_THROW(encode_command(1, Command::identify, {1, 2, 3, 4, 5}), std::invalid_argument);
}

TEST(AckEncoder, MatchesGoldenFrames) {
  EXPECT_EQ(ack_bytes(1, MAGCAL_CMD_IDENTIFY, MAGCAL_ACK_OK, {1, 0, 0, 'H', '4', '3', 75, 1, 1}),
            kAckIdentify);
  EXPECT_EQ(ack_bytes(2, MAGCAL_CMD_SET_RATE, MAGCAL_ACK_OK, {160}), kAckRate);
  EXPECT_EQ(ack_bytes(3, MAGCAL_CMD_SET_RANGE, MAGCAL_ACK_OK, {5}), kAckRange);
  EXPECT_EQ(ack_bytes(4, MAGCAL_CMD_STREAM, MAGCAL_ACK_OK, {1}), kAckStreamOn);
  EXPECT_EQ(ack_bytes(5, MAGCAL_CMD_STREAM, MAGCAL_ACK_OK, {0}), kAckStreamOff);
  Bytes self_test(MAGCAL_SELF_TEST_PAYLOAD);
  self_test[0] = 5;
  const std::int16_t values[6] = {452, 451, 421, -452, -450, -421};
  for (std::size_t i = 0; i < 6; ++i) magcal_put_i16_be(self_test.data() + 1 + 2 * i, values[i]);
  EXPECT_EQ(ack_bytes(6, MAGCAL_CMD_SELF_TEST, MAGCAL_ACK_OK, self_test), kAckSelfTest);
  EXPECT_EQ(ack_bytes(0x0107, MAGCAL_CMD_RESET, MAGCAL_ACK_OK), kAckReset);
  for (const NakCase& nak : kNaks) {
    // A NAK carries no payload even when one is handed in.
    EXPECT_EQ(ack_bytes(nak.sequence, nak.command, static_cast<std::uint8_t>(nak.status), {1, 2}),
              nak.bytes)
        << to_string(nak.status);
  }
}

TEST(AckParser, ParsesEveryGoldenAck) {
  const auto identify = parse(kAckIdentify);
  ASSERT_EQ(identify.size(), 1u);
  const auto id = parse_identity(identify[0]);
  ASSERT_TRUE(id.has_value());
  EXPECT_EQ(identify[0].sequence, 1);
  EXPECT_EQ(id->firmware_major, 1u);
  EXPECT_EQ(id->firmware_minor, 0u);
  EXPECT_EQ(id->chip, Chip::hmc5883l);
  EXPECT_EQ(id->chip_id_bytes, (std::array<std::uint8_t, 3>{'H', '4', '3'}));
  EXPECT_EQ(id->rate_hz, 75u);
  EXPECT_EQ(id->gain_code, 1u);
  EXPECT_TRUE(id->streaming);

  for (const auto& [bytes, command, value] : {std::tuple{kAckRate, MAGCAL_CMD_SET_RATE, 160u},
                                              std::tuple{kAckRange, MAGCAL_CMD_SET_RANGE, 5u},
                                              std::tuple{kAckStreamOn, MAGCAL_CMD_STREAM, 1u},
                                              std::tuple{kAckStreamOff, MAGCAL_CMD_STREAM, 0u}}) {
    const auto acks = parse(bytes);
    ASSERT_EQ(acks.size(), 1u);
    EXPECT_TRUE(acks[0].ok());
    EXPECT_EQ(acks[0].command, command);
    ASSERT_EQ(acks[0].payload_size, 1u);
    EXPECT_EQ(acks[0].payload[0], value);
  }

  const auto self_test = parse(kAckSelfTest);
  ASSERT_EQ(self_test.size(), 1u);
  const auto reading = parse_self_test(self_test[0]);
  ASSERT_TRUE(reading.has_value());
  EXPECT_EQ(reading->gain_code, 5u);
  EXPECT_EQ(reading->positive, (std::array<std::int16_t, 3>{452, 451, 421}));
  EXPECT_EQ(reading->negative, (std::array<std::int16_t, 3>{-452, -450, -421}));

  const auto reset = parse(kAckReset);
  ASSERT_EQ(reset.size(), 1u);
  EXPECT_EQ(reset[0].sequence, 0x0107);
  EXPECT_EQ(reset[0].payload_size, 0u);

  for (const NakCase& nak : kNaks) {
    const auto acks = parse(nak.bytes);
    ASSERT_EQ(acks.size(), 1u);
    EXPECT_EQ(acks[0].status, nak.status);
    EXPECT_EQ(acks[0].sequence, nak.sequence);
    EXPECT_EQ(acks[0].command, nak.command);
    EXPECT_FALSE(parse_identity(acks[0]).has_value());
    EXPECT_FALSE(parse_self_test(acks[0]).has_value());
  }
  EXPECT_EQ(to_string(AckStatus::not_supported), "NOT_SUPPORTED");
  EXPECT_EQ(to_string(static_cast<AckStatus>(0x42)), "NAK_0x42");
}

// A data frame, then an ack, then a heartbeat: the acks are found among the data frames, which
// pass by without a count.
TEST(AckParser, FindsAcksAmongDataFramesAndNoise) {
  const Bytes data = {0xA5, 0x5A, 0x01, 0x0A, 0x01, 0x02, 0x00, 0x01,
                      0x00, 0x64, 0x01, 0x2C, 0xFF, 0xFB, 0xDC, 0xB0};
  const Bytes heartbeat = {0xA5, 0x5A, 0x01, 0x0A, 0x00, 0x07, 0xFF, 0x00,
                           0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xA0, 0x55};
  const Bytes stream = concat(
      {data, {0xA5, 0xA5, 0x5B}, kAckIdentify, data, kNaks[0].bytes, heartbeat, kAckSelfTest});
  AckParser whole;
  const auto acks = parse(stream, whole);
  ASSERT_EQ(acks.size(), 3u);
  EXPECT_EQ(acks[0].command, MAGCAL_CMD_IDENTIFY);
  EXPECT_EQ(acks[1].status, AckStatus::unknown_command);
  EXPECT_EQ(acks[2].command, MAGCAL_CMD_SELF_TEST);
  EXPECT_EQ(whole.counters().acks, 3u);
  EXPECT_EQ(whole.counters().bytes_in, stream.size());
  // "A5 5B A5": a wrong version at the stray sync, counted, then the real ack decodes.
  EXPECT_EQ(whole.counters().bad_header, 1u);
  EXPECT_EQ(whole.counters().bad_crc, 0u);

  // Byte by byte gives the same.
  AckParser bytewise;
  std::vector<Ack> one_by_one;
  for (std::uint8_t b : stream) bytewise.feed(&b, 1, one_by_one);
  ASSERT_EQ(one_by_one.size(), acks.size());
  for (std::size_t i = 0; i < acks.size(); ++i) EXPECT_EQ(one_by_one[i].sequence, acks[i].sequence);
  EXPECT_EQ(bytewise.counters().bad_header, whole.counters().bad_header);
}

// A text device that also answers commands: its acks among the lines. Fed raw, the ascii
// decoder counts the ack as bad lines and loses the line the ack's tail is glued to (the
// identify ack holds a CR); the stream the parser hands on without its acks decodes every
// line and nothing else, in one feed or byte by byte.
TEST(AckParser, HandsOnTheStreamWithoutItsAcksSoATextDecoderSeesOnlyLines) {
  const Bytes lines = bytes_of("10,20,30\n11,21,31\n");
  const Bytes after = bytes_of("12,22,32\n13,23,33\n");
  const Bytes stream =
      concat({lines, kAckIdentify, after, {0xA5}, kNaks[4].bytes, lines, kAckSelfTest});
  const DecoderOptions ascii = options_for(Format::ascii);
  const Decoded raw = decode(ascii, stream);
  EXPECT_GT(raw.counters.bad_lines, 0u);  // the problem this parser's output removes
  EXPECT_LT(raw.samples.size(), 5u);

  const Bytes expected = concat({lines, after, {0xA5}, lines});
  for (const bool bytewise : {false, true}) {
    AckParser parser;
    const auto [acks, others] = split(stream, parser, bytewise);
    EXPECT_EQ(acks.size(), 3u) << bytewise;
    EXPECT_EQ(others, expected) << bytewise;  // a stray sync byte is not an ack's: passed on
    const Decoded clean = decode(ascii, others);
    EXPECT_EQ(clean.counters.bad_lines, 1u) << bytewise;  // the stray 0xA5's line only
    EXPECT_EQ(clean.samples.size(), 5u) << bytewise;
  }
}

// A false ack header claiming 17 payload bytes holds a whole NAK and the start of an identify
// ack before its CRC fails. The NAK found on the rescan has bytes held behind it: they are
// judged again, so the identify ack after it is found and the false header's bytes handed on.
TEST(AckParser, AnAckFoundOnARescanKeepsTheBytesHeldBehindIt) {
  const Bytes false_header = {0xA5, 0x5B, 0x01, 0x11, 0x00, 0x06, 0x05, 0x00};
  const Bytes stream = concat({false_header, kNaks[4].bytes, kAckIdentify});
  for (const bool bytewise : {false, true}) {
    AckParser parser;
    const auto [acks, others] = split(stream, parser, bytewise);
    ASSERT_EQ(acks.size(), 2u) << bytewise;
    EXPECT_EQ(acks[1].command, MAGCAL_CMD_IDENTIFY) << bytewise;
    EXPECT_EQ(others, false_header) << bytewise;
    EXPECT_TRUE(parser.held().empty()) << bytewise;
    EXPECT_EQ(parser.counters().bad_crc, 1u) << bytewise;
  }
}

// Every single corrupted byte of an ack loses that ack only (the CRC catches it) and never the
// ack after it: the parser drops one byte and rescans, never skipping a claimed length.
TEST(AckParser, ACorruptByteLosesOnlyItsOwnAck) {
  for (std::size_t i = 2; i < kAckSelfTest.size(); ++i) {
    for (unsigned flip : {0x01u, 0x80u, 0xFFu}) {
      Bytes bad = kAckSelfTest;
      bad[i] = static_cast<std::uint8_t>(bad[i] ^ flip);
      AckParser parser;
      const auto acks = parse(concat({bad, kAckReset}), parser);
      ASSERT_FALSE(acks.empty()) << "byte " << i;
      EXPECT_EQ(acks.back().command, MAGCAL_CMD_RESET) << "byte " << i;
      EXPECT_EQ(acks.size(), 1u) << "byte " << i;
      EXPECT_EQ(parser.counters().bad_crc + parser.counters().bad_header, 1u) << "byte " << i;
    }
  }
}

TEST(AckParser, RandomBytesYieldNoAck) {
  std::mt19937 rng(13);
  Bytes noise(1 << 16);
  for (auto& b : noise) b = static_cast<std::uint8_t>(rng());
  AckParser parser;
  EXPECT_TRUE(parse(noise, parser).empty());
  EXPECT_EQ(parser.counters().bytes_in, noise.size());
}

std::vector<CommandFrame> parse_commands(const Bytes& bytes, bool bytewise) {
  CommandParser parser;
  std::vector<CommandFrame> out;
  if (bytewise) {
    for (std::uint8_t b : bytes) parser.feed(&b, 1, out);
  } else {
    parser.feed(bytes.data(), bytes.size(), out);
  }
  return out;
}

// A false command header (every length it may claim) holds the start of an identify, up to all
// of it, before its CRC fails; it is handed out as a bad-CRC frame and rescanned past its first
// byte. Both commands behind it come out: none of the bytes held behind a found frame is lost.
TEST(CommandParser, CommandsHeldBehindAFalseHeaderAllComeOut) {
  for (std::uint8_t length = 3; length <= 3 + MAGCAL_CMD_MAX_ARGS; ++length) {
    const Bytes stream = concat({{0xA5, 0x5C, 0x01, length}, kIdentify, kSetRate160});
    for (const bool bytewise : {false, true}) {
      SCOPED_TRACE(::testing::Message()
                   << "length " << unsigned{length} << " bytewise " << bytewise);
      const auto frames = parse_commands(stream, bytewise);
      ASSERT_EQ(frames.size(), 3u);
      EXPECT_FALSE(frames[0].crc_ok);
      EXPECT_TRUE(frames[1].crc_ok);
      EXPECT_EQ(frames[1].command, MAGCAL_CMD_IDENTIFY);
      EXPECT_EQ(frames[1].sequence, 1u);
      EXPECT_TRUE(frames[2].crc_ok);
      EXPECT_EQ(frames[2].command, MAGCAL_CMD_SET_RATE);
      ASSERT_EQ(frames[2].arg_count, 1u);
      EXPECT_EQ(frames[2].args[0], 160u);
    }
  }
}

// The datasheet's limits at gain 5 (243..575), scaled by the gain's sensitivity elsewhere.
TEST(SelfTestLimits, AreTheDatasheetsAtGainFiveAndScaleWithGain) {
  std::int16_t low = 0, high = 0;
  magcal_hmc5883l_self_test_limits(5, &low, &high);
  EXPECT_EQ(low, 243);
  EXPECT_EQ(high, 575);
  magcal_hmc5883l_self_test_limits(6, &low, &high);  // 330 LSB/Ga
  EXPECT_EQ(low, 206);
  EXPECT_EQ(high, 487);
  magcal_hmc5883l_self_test_limits(1, &low, &high);  // 1090 LSB/Ga
  EXPECT_EQ(low, 679);
  EXPECT_EQ(high, 1607);
}

TEST(SelfTestJudgement, PassesAHealthyChipAndNamesEveryAxisOutOfLimits) {
  SelfTestReading healthy{5, {452, 451, 421}, {-452, -450, -421}};
  const SelfTestJudgement good = judge_self_test(healthy);
  EXPECT_TRUE(good.pass);
  EXPECT_TRUE(good.reasons.empty());
  EXPECT_EQ(good.low, 243);
  EXPECT_EQ(good.high, 575);

  SelfTestReading stuck = healthy;
  stuck.positive[0] = 0;  // a dead X strap
  stuck.negative[0] = 0;
  stuck.negative[2] = -600;  // Z too strong
  const SelfTestJudgement bad = judge_self_test(stuck);
  EXPECT_FALSE(bad.pass);
  ASSERT_EQ(bad.reasons.size(), 3u);
  EXPECT_EQ(bad.reasons[0], "x positive bias 0 counts outside 243..575");
  EXPECT_EQ(bad.reasons[1], "x negative bias 0 counts outside -575..-243");
  EXPECT_EQ(bad.reasons[2], "z negative bias -600 counts outside -575..-243");
}

TEST(Rates, AreEachChipsOwn) {
  for (unsigned hz : {15u, 30u, 75u, 160u})
    EXPECT_TRUE(magcal_rate_supported(MAGCAL_CHIP_HMC5883L, hz));
  for (unsigned hz : {10u, 50u, 100u, 200u})
    EXPECT_TRUE(magcal_rate_supported(MAGCAL_CHIP_QMC5883L, hz));
  EXPECT_FALSE(magcal_rate_supported(MAGCAL_CHIP_HMC5883L, 200));
  EXPECT_FALSE(magcal_rate_supported(MAGCAL_CHIP_QMC5883L, 75));
  EXPECT_FALSE(magcal_rate_supported(MAGCAL_CHIP_NONE, 75));
  EXPECT_TRUE(magcal_gain_supported(MAGCAL_CHIP_HMC5883L, 7));
  EXPECT_FALSE(magcal_gain_supported(MAGCAL_CHIP_QMC5883L, 2));
}

}  // namespace
}  // namespace magcal::protocol::testing
