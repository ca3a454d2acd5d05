// `auto`: detects the format from the stream, independently of chunking.
#include <gtest/gtest.h>

#include "decode_helpers.hpp"
#include "magcal/protocol/frame.h"

namespace magcal::protocol::testing {
namespace {

Bytes binary_stream() {
  Bytes stream = bytes_of("bridge v1 booting\r\n");  // a text banner before the frames
  for (std::uint16_t i = 0; i < 50; ++i) {
    std::uint8_t registers[6];
    magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, static_cast<std::int16_t>(i), -1, 2);
    std::uint8_t frame[MAGCAL_FRAME_SIZE];
    magcal_frame_encode(frame, i, MAGCAL_CHIP_HMC5883L, 1, registers);
    stream.insert(stream.end(), frame, frame + MAGCAL_FRAME_SIZE);
  }
  return stream;
}

TEST(AutoDecoder, DetectsEachFormatAndDecodesLikeTheExplicitDecoder) {
  const std::vector<std::pair<Format, Bytes>> streams = {
      {Format::binary, binary_stream()},
      {Format::ascii, bytes_of("hello\r\nX: 1 Y: 2 Z: 3\r\n4,5,6\r\n")},
      {Format::motioncal,
       bytes_of("Uni:1,2,3,4,5,6,7,8,9\r\nRaw:0,0,0,0,0,0,7,8,9\r\nRaw:0,0,0,0,0,0,1,2,3\r\n")},
  };
  for (const auto& [format, stream] : streams) {
    SCOPED_TRACE(to_string(format));
    const Decoded explicit_decode = decode(options_for(format), stream);
    ASSERT_FALSE(explicit_decode.samples.empty());
    for (std::size_t chunk : {0u, 1u, 3u, 16u, 1000u}) {
      const Decoded detected = decode(options_for(Format::automatic), stream, chunk);
      EXPECT_EQ(detected.format, format);
      EXPECT_TRUE(same_samples(detected.samples, explicit_decode.samples));
      EXPECT_TRUE(same_counters(detected.counters, explicit_decode.counters));
    }
  }
}

TEST(AutoDecoder, UndecidedUntilASampleArrives) {
  auto decoder = make_decoder(options_for(Format::automatic));
  std::vector<Sample> out;
  const Bytes noise = bytes_of("no numbers here\n\xA5\x5A\x01 junk\n");
  decoder->feed(noise.data(), noise.size(), out);
  EXPECT_EQ(decoder->format(), Format::automatic);
  EXPECT_EQ(decoder->counters().bytes_in, noise.size());
  EXPECT_GT(decoder->counters().bad_lines, 0u);
  const Bytes line = bytes_of("1 2 3\n");
  decoder->feed(line.data(), line.size(), out);
  EXPECT_EQ(decoder->format(), Format::ascii);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(decoder->counters().bytes_in, noise.size() + line.size());
}

TEST(AutoDecoder, UndecidedMotionCalUniLinesAreCountedAsIgnoredLikeUnderMotionCal) {
  const Bytes stream =
      bytes_of("Uni:1,2,3,4,5,6,7,8,9\r\nUni:0.1,0.2,0.3,4,5,6,7,8,9\r\nUni:1,2,3,4,5,6,7,8,9\r\n");
  const Decoded motioncal = decode(options_for(Format::motioncal), stream);
  ASSERT_EQ(motioncal.counters.lines_ignored, 3u);
  ASSERT_EQ(motioncal.counters.bad_lines, 0u);
  for (std::size_t chunk : {0u, 1u, 7u}) {
    const Decoded detected = decode(options_for(Format::automatic), stream, chunk);
    EXPECT_EQ(detected.format, Format::automatic);  // no Raw: line yet, so still undecided
    EXPECT_EQ(detected.counters.lines_ignored, 3u);
    EXPECT_EQ(detected.counters.bad_lines, 0u);
  }
}

// FORMAT.md's golden heartbeat (sequence 7): a bridge alive without its sensor. Its length byte
// 0x0A is a line end to the text decoders.
const Bytes kGoldenHeartbeat = {0xA5, 0x5A, 0x01, 0x0A, 0x00, 0x07, 0xFF, 0x00,
                                0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xA0, 0x55};

TEST(AutoDecoder, HeartbeatsAloneDecideBinaryWithoutAnyBadLine) {
  Bytes stream = bytes_of("bridge v1 booting\r\n");
  for (int i = 0; i < 20; ++i)
    stream.insert(stream.end(), kGoldenHeartbeat.begin(), kGoldenHeartbeat.end());
  const Decoded binary = decode(options_for(Format::binary), stream);
  ASSERT_EQ(binary.counters.heartbeats, 20u);
  for (std::size_t chunk : {0u, 1u, 3u, 15u, 16u, 17u}) {
    SCOPED_TRACE(chunk);
    const Decoded detected = decode(options_for(Format::automatic), stream, chunk);
    EXPECT_EQ(detected.format, Format::binary);
    EXPECT_TRUE(detected.samples.empty());  // a heartbeat is no reading
    EXPECT_EQ(detected.counters.bad_lines, 0u);
    EXPECT_TRUE(same_counters(detected.counters, binary.counters));
  }
  // Decided at the heartbeat's last byte, not before: its first 15 bytes prove nothing yet.
  auto decoder = make_decoder(options_for(Format::automatic));
  std::vector<Sample> out;
  decoder->feed(kGoldenHeartbeat.data(), kGoldenHeartbeat.size() - 1, out);
  EXPECT_EQ(decoder->format(), Format::automatic);
  decoder->feed(&kGoldenHeartbeat.back(), 1, out);
  EXPECT_EQ(decoder->format(), Format::binary);
}

TEST(AutoDecoder, AHeartbeatWithABadCrcDecidesNothing) {
  Bytes damaged = kGoldenHeartbeat;
  damaged.back() ^= 0x01;
  const Decoded detected = decode(options_for(Format::automatic), damaged);
  EXPECT_EQ(detected.format, Format::automatic);
  EXPECT_EQ(detected.counters.bad_crc, 1u);
  EXPECT_EQ(detected.counters.heartbeats, 0u);
}

TEST(AutoDecoder, AnOverflowReadingDecidesBinaryAndIsNoSample) {
  std::uint8_t registers[6];
  magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, MAGCAL_HMC5883L_OVERFLOW, 0, 0);
  Bytes frame(MAGCAL_FRAME_SIZE);
  magcal_frame_encode(frame.data(), 1, MAGCAL_CHIP_HMC5883L, 1, registers);
  const Decoded detected = decode(options_for(Format::automatic), frame);
  EXPECT_EQ(detected.format, Format::binary);
  EXPECT_TRUE(detected.samples.empty());
  EXPECT_EQ(detected.counters.overflow, 1u);
}

// An ack the caller took out of the stream is a binary bridge's answer: it decides binary while
// undecided, and the frames after it decode; once text is decided, one changes nothing.
TEST(AutoDecoder, AnAckNotedDecidesBinaryOnlyWhileUndecided) {
  auto decoder = make_decoder(options_for(Format::automatic));
  std::vector<Sample> out;
  const Bytes banner = bytes_of("bridge v1 booting\r\n");
  decoder->feed(banner.data(), banner.size(), out);
  decoder->note_ack();
  EXPECT_EQ(decoder->format(), Format::binary);
  EXPECT_EQ(decoder->counters().bad_lines, 0u);
  const Bytes frames = binary_stream();
  decoder->feed(frames.data(), frames.size(), out);
  EXPECT_EQ(out.size(), 50u);

  auto text = make_decoder(options_for(Format::automatic));
  const Bytes line = bytes_of("1 2 3\n");
  out.clear();
  text->feed(line.data(), line.size(), out);
  text->note_ack();
  EXPECT_EQ(text->format(), Format::ascii);
  text->feed(line.data(), line.size(), out);
  EXPECT_EQ(out.size(), 2u);
}

TEST(FormatNames, RoundTrip) {
  for (Format f : {Format::binary, Format::ascii, Format::motioncal, Format::automatic}) {
    EXPECT_EQ(parse_format(to_string(f)), f);
  }
  EXPECT_EQ(parse_format("automatic"), Format::automatic);
  EXPECT_FALSE(parse_format("nmea"));
  for (Chip c : {Chip::hmc5883l, Chip::qmc5883l}) EXPECT_EQ(parse_chip(to_string(c)), c);
  EXPECT_FALSE(parse_chip("lsm303"));
  for (Units u : {Units::counts, Units::microtesla, Units::gauss, Units::milligauss})
    EXPECT_EQ(parse_units(to_string(u)), u);
  EXPECT_FALSE(parse_units("tesla"));
}

}  // namespace
}  // namespace magcal::protocol::testing
