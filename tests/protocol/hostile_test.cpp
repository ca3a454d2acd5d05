// Hostile input for every decoder: random bytes, runs of 0x00/0xFF/sync bytes, garbage bursts,
// endless lines. No bogus samples, bounded memory, and decoding resumes right after.
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "alloc_counter.hpp"
#include "decode_helpers.hpp"
#include "magcal/protocol/frame.h"

namespace magcal::protocol::testing {
namespace {

const Format kAllFormats[] = {Format::binary, Format::ascii, Format::motioncal, Format::automatic};

Bytes random_bytes(std::size_t size, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  Bytes b(size);
  for (auto& byte : b) byte = static_cast<std::uint8_t>(rng());
  return b;
}

Bytes good_frame(std::uint16_t sequence) {
  std::uint8_t registers[6];
  magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, 11, -22, 33);
  Bytes frame(MAGCAL_FRAME_SIZE);
  magcal_frame_encode(frame.data(), sequence, MAGCAL_CHIP_HMC5883L, 1, registers);
  return frame;
}

// What a stream must decode to right after the hostile part, per format.
Bytes good_tail(Format format) {
  switch (format) {
    case Format::binary:
      return concat({good_frame(1), good_frame(2)});
    case Format::ascii:
      return bytes_of("\n11,-22,33\n11,-22,33\n");
    case Format::motioncal:
      return bytes_of("\nRaw:0,0,0,0,0,0,11,-22,33\nRaw:0,0,0,0,0,0,11,-22,33\n");
    case Format::automatic:
      break;
  }
  return concat({good_frame(1), good_frame(2)});
}

TEST(Hostile, AllocationCounterSeesAllocations) {
  // The memory tests below are only as good as this counter.
  const std::size_t before = live_heap_bytes();
  auto grown = std::make_unique<std::vector<char>>(100000);
  EXPECT_GE(live_heap_bytes() - before, 100000u);
  grown.reset();
  EXPECT_EQ(live_heap_bytes(), before);
}

TEST(Hostile, OneMegabyteOfRandomBytesYieldsNoSample) {
  // A false binary frame needs A5 5A 01 0A at a position (2^-32), a matching CRC (2^-16) and a
  // valid chip/gain: ~1e-9 expected in 1 MB. Text needs a line of only printable bytes forming
  // three numbers: random bytes are printable with p = 95/256, so lines of more than a few
  // characters are nearly all rejected. Zero is the right expectation for these seeds.
  for (std::uint64_t seed : {11u, 12u, 13u}) {
    const Bytes noise = random_bytes(1 << 20, seed);
    for (Format format : kAllFormats) {
      SCOPED_TRACE(to_string(format));
      const Decoded d = decode(options_for(format), noise);
      EXPECT_EQ(d.samples.size(), 0u);
      EXPECT_EQ(d.counters.frames_ok, 0u);
      EXPECT_LE(d.counters.bytes_discarded, d.counters.bytes_in);
    }
  }
}

TEST(Hostile, CrcFalsePositivesStayNearOneIn65536) {
  // The worst case for the CRC: every 16 bytes a valid header, chip and gain, then random
  // sequence, data and CRC. Each candidate passes with p = 2^-16; 4 * 65536 candidates -> 4
  // expected. Poisson(4) exceeds 16 with p ~ 1e-6, so 16 bounds it without flakiness.
  std::mt19937_64 rng(99);
  Bytes stream;
  const std::size_t candidates = 4 * 65536;
  stream.reserve(candidates * MAGCAL_FRAME_SIZE);
  for (std::size_t i = 0; i < candidates; ++i) {
    const std::uint8_t header[8] = {
        0xA5, 0x5A, 0x01, 0x0A, static_cast<std::uint8_t>(rng()), static_cast<std::uint8_t>(rng()),
        0x00, 0x01};
    stream.insert(stream.end(), header, header + 8);
    for (int k = 0; k < 8; ++k) stream.push_back(static_cast<std::uint8_t>(rng()));
  }
  const Decoded d = decode(options_for(Format::binary), stream);
  EXPECT_LE(d.samples.size(), 16u);
  EXPECT_GE(d.counters.bad_crc, candidates - 16);
}

TEST(Hostile, RunsOfConstantBytesThenResyncRightAfter) {
  for (std::uint8_t fill :
       std::initializer_list<std::uint8_t>{0x00, 0xFF, 0xA5, 0x5A, 0x0A, 0x0D, 0x20, 0x31}) {
    for (Format format : kAllFormats) {
      SCOPED_TRACE(std::string(to_string(format)) + " fill " + std::to_string(fill));
      const Bytes stream = concat({Bytes(64 * 1024, fill), good_tail(format)});
      const Decoded d = decode(options_for(format), stream);
      // The first frame/line after the run decodes (a run of '1's ends as one overlong line).
      ASSERT_EQ(d.samples.size(), 2u);
      EXPECT_EQ(d.samples[0].x, 11);
      EXPECT_EQ(d.samples[1].z, 33);
    }
  }
}

TEST(Hostile, AlternatingSyncPatternThenAFrame) {
  Bytes stream;
  for (int i = 0; i < 20000; ++i) {
    stream.push_back(0xA5);
    stream.push_back(0x5A);
    if (i % 3 == 0) stream.push_back(0x01);
  }
  stream = concat({stream, good_frame(5)});
  const Decoded d = decode(options_for(Format::binary), stream);
  ASSERT_EQ(d.samples.size(), 1u);
  EXPECT_EQ(d.samples[0].sequence, 5u);
  EXPECT_TRUE(same_counters(d.counters, decode(options_for(Format::binary), stream, 1).counters));
}

TEST(Hostile, GarbageBurstsBetweenGoodDataLoseNothing) {
  for (Format format : {Format::binary, Format::ascii, Format::motioncal}) {
    SCOPED_TRACE(to_string(format));
    std::mt19937_64 rng(5);
    Bytes stream;
    int sent = 0;
    for (int i = 0; i < 500; ++i) {
      // A text burst must end its line to leave the next line whole; binary needs no help.
      Bytes burst = random_bytes(1 + rng() % 300, rng());
      if (format != Format::binary) burst.push_back('\n');
      const Bytes tail = good_tail(format);
      stream.insert(stream.end(), burst.begin(), burst.end());
      stream.insert(stream.end(), tail.begin(), tail.end());
      sent += 2;
    }
    const Decoded d = decode(options_for(format), stream);
    EXPECT_EQ(d.samples.size(), static_cast<std::size_t>(sent));
    for (const Sample& s : d.samples) {
      EXPECT_EQ(s.x, 11);
      EXPECT_EQ(s.y, -22);
      EXPECT_EQ(s.z, 33);
    }
  }
}

TEST(Hostile, EndlessLineIsOneBadLineAndMemoryStaysBounded) {
  for (Format format : {Format::ascii, Format::motioncal, Format::automatic}) {
    SCOPED_TRACE(to_string(format));
    auto decoder = make_decoder(options_for(format));
    std::vector<Sample> out;
    out.reserve(16);
    const Bytes digits(64 * 1024, '7');
    const std::size_t before = live_heap_bytes();
    std::size_t peak = 0;
    for (int i = 0; i < 64; ++i) {  // 4 MB with no line end
      decoder->feed(digits.data(), digits.size(), out);
      peak = std::max(peak, live_heap_bytes() - before);
    }
    // The decoders hold at most one line (kMaxLineBytes) plus fixed state: nothing grows.
    EXPECT_LT(peak, 4096u);
    EXPECT_TRUE(out.empty());
    const Bytes tail = good_tail(format);
    decoder->feed(tail.data(), tail.size(), out);
    ASSERT_EQ(out.size(), 2u);
    EXPECT_EQ(out[0].x, 11);
    if (format != Format::automatic) {
      EXPECT_EQ(decoder->counters().bad_lines, 1u);
    }
  }
}

TEST(Hostile, BinaryDecoderMemoryDoesNotGrowWithInput) {
  auto decoder = make_decoder(options_for(Format::binary));
  std::vector<Sample> out;
  out.reserve(16);
  const Bytes noise = random_bytes(1 << 20, 3);
  const std::size_t before = live_heap_bytes();
  for (int i = 0; i < 8; ++i) decoder->feed(noise.data(), noise.size(), out);
  EXPECT_LT(live_heap_bytes() - before, 1024u);
}

}  // namespace
}  // namespace magcal::protocol::testing
