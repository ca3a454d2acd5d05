// The `binary` decoder: golden frames, resync, chunking, sequence and gain handling.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "decode_helpers.hpp"
#include "magcal/protocol/frame.h"

namespace magcal::protocol::testing {
namespace {

// Golden frames, bytes written out (CRCs computed independently, not by frame.h).
// HMC5883L, seq 0x0102, gain 1; X=100, Z=300, Y=-5 as registers X, Z, Y big-endian.
const Bytes kHmcFrame = {0xA5, 0x5A, 0x01, 0x0A, 0x01, 0x02, 0x00, 0x01,
                         0x00, 0x64, 0x01, 0x2C, 0xFF, 0xFB, 0xDC, 0xB0};
// QMC5883L, seq 0xFFFF, gain 0 (+-2 G); X=-2, Y=1000, Z=-12000 little-endian.
const Bytes kQmcFrame = {0xA5, 0x5A, 0x01, 0x0A, 0xFF, 0xFF, 0x01, 0x00,
                         0xFE, 0xFF, 0xE8, 0x03, 0x20, 0xD1, 0xED, 0x28};
// HMC5883L, seq 0, gain 5; X = -4096 (overflow), Z = 16, Y = 32.
const Bytes kHmcOverflowFrame = {0xA5, 0x5A, 0x01, 0x0A, 0x00, 0x00, 0x00, 0x05,
                                 0xF0, 0x00, 0x00, 0x10, 0x00, 0x20, 0x0A, 0xAB};
// HMC5883L, seq 3, gain 7; X = 2047, Z = -2048, Y = 0 (the 12-bit range's ends).
const Bytes kHmcExtremesFrame = {0xA5, 0x5A, 0x01, 0x0A, 0x00, 0x03, 0x00, 0x07,
                                 0x07, 0xFF, 0xF8, 0x00, 0x00, 0x00, 0x39, 0xD1};
// Heartbeat (chip 0xFF: bridge alive, no sensor), next sequence 7, gain 0, data all zero.
const Bytes kHeartbeatFrame = {0xA5, 0x5A, 0x01, 0x0A, 0x00, 0x07, 0xFF, 0x00,
                               0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xA0, 0x55};

Bytes with_byte(const Bytes& frame, std::size_t index, std::uint8_t value) {
  Bytes changed;
  for (std::size_t i = 0; i < frame.size(); ++i) changed.push_back(i == index ? value : frame[i]);
  return changed;
}

Bytes encoded(std::uint16_t sequence, std::uint8_t chip, std::uint8_t gain, std::int16_t x,
              std::int16_t y, std::int16_t z) {
  std::uint8_t registers[6];
  magcal_pack_registers(registers, chip, x, y, z);
  Bytes frame(MAGCAL_FRAME_SIZE);
  magcal_frame_encode(frame.data(), sequence, chip, gain, registers);
  return frame;
}

TEST(FrameEncoder, CrcIsCcittFalse) {
  // The catalogue check value of CRC-16/CCITT-FALSE over "123456789".
  const Bytes check = bytes_of("123456789");
  EXPECT_EQ(magcal_crc16_ccitt_false(check.data(), check.size()), 0x29B1);
}

TEST(FrameEncoder, MatchesGoldenFrames) {
  EXPECT_EQ(encoded(0x0102, MAGCAL_CHIP_HMC5883L, 1, 100, -5, 300), kHmcFrame);
  EXPECT_EQ(encoded(0xFFFF, MAGCAL_CHIP_QMC5883L, 0, -2, 1000, -12000), kQmcFrame);
  EXPECT_EQ(encoded(0, MAGCAL_CHIP_HMC5883L, 5, -4096, 32, 16), kHmcOverflowFrame);
  EXPECT_EQ(encoded(3, MAGCAL_CHIP_HMC5883L, 7, 2047, 0, -2048), kHmcExtremesFrame);
}

struct GoldenCase {
  const char* legend;
  Bytes stream;
  std::vector<std::array<double, 3>> samples;
  std::uint64_t bad_crc, bad_header, overflow, bytes_discarded;
};

TEST(BinaryDecoder, GoldenTable) {
  const std::vector<GoldenCase> cases = {
      {"one HMC5883L frame", kHmcFrame, {{100, -5, 300}}, 0, 0, 0, 0},
      {"one QMC5883L frame", kQmcFrame, {{-2, 1000, -12000}}, 0, 0, 0, 0},
      {"HMC5883L overflow (-4096) is dropped and counted", kHmcOverflowFrame, {}, 0, 0, 1, 0},
      {"HMC5883L range ends", kHmcExtremesFrame, {{2047, 0, -2048}}, 0, 0, 0, 0},
      {"garbage then a frame",
       concat({{0x00, 0x13, 0x5A}, kHmcFrame}),
       {{100, -5, 300}},
       0,
       0,
       0,
       3},
      {"a lone sync byte before a frame",
       concat({{0xA5}, kQmcFrame}),
       {{-2, 1000, -12000}},
       0,
       0,
       0,
       1},
      {"bad CRC: no sample, all 16 bytes dropped one by one",
       with_byte(kHmcFrame, 15, 0xB1),
       {},
       1,
       0,
       0,
       16},
      {"bad version", with_byte(kHmcFrame, 2, 0x02), {}, 0, 1, 0, 16},
      {"bad length, then a good frame right after (no skip by claimed length)",
       concat({with_byte(kHmcFrame, 3, 0xFF), kQmcFrame}),
       {{-2, 1000, -12000}},
       0,
       1,
       0,
       16},
      {"a frame cut short, then a good frame",
       concat({Bytes(kHmcFrame.begin(), kHmcFrame.begin() + 9), kQmcFrame}),
       {{-2, 1000, -12000}},
       1,
       0,
       0,
       9},
      {"corrupted data byte between two good frames",
       concat({kHmcFrame, with_byte(kQmcFrame, 9, 0x00), kHmcExtremesFrame}),
       {{100, -5, 300}, {2047, 0, -2048}},
       1,
       0,
       0,
       16},
      {"unknown chip id with a valid CRC", encoded(7, 9, 1, 1, 2, 3), {}, 0, 1, 0, 16},
      {"HMC5883L gain code 8 does not exist",
       encoded(7, MAGCAL_CHIP_HMC5883L, 8, 1, 2, 3),
       {},
       0,
       1,
       0,
       16},
      {"QMC5883L gain code 2 does not exist",
       encoded(7, MAGCAL_CHIP_QMC5883L, 2, 1, 2, 3),
       {},
       0,
       1,
       0,
       16},
      {"QMC5883L saturated axis counts as overflow",
       encoded(7, MAGCAL_CHIP_QMC5883L, 1, 1, 32767, 3),
       {},
       0,
       0,
       1,
       0},
  };
  for (const GoldenCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const Decoded d = decode(options_for(Format::binary), c.stream);
    ASSERT_EQ(d.samples.size(), c.samples.size());
    for (std::size_t i = 0; i < c.samples.size(); ++i) {
      EXPECT_EQ(d.samples[i].x, c.samples[i][0]);
      EXPECT_EQ(d.samples[i].y, c.samples[i][1]);
      EXPECT_EQ(d.samples[i].z, c.samples[i][2]);
    }
    EXPECT_EQ(d.counters.bad_crc, c.bad_crc);
    EXPECT_EQ(d.counters.bad_header, c.bad_header);
    EXPECT_EQ(d.counters.overflow, c.overflow);
    EXPECT_EQ(d.counters.bytes_discarded, c.bytes_discarded);
    EXPECT_EQ(d.counters.frames_ok, c.samples.size());
    EXPECT_EQ(d.counters.bytes_in, c.stream.size());
    // The same answer byte by byte.
    const Decoded bytewise = decode(options_for(Format::binary), c.stream, 1);
    EXPECT_TRUE(same_samples(d.samples, bytewise.samples));
    EXPECT_TRUE(same_counters(d.counters, bytewise.counters));
  }
}

TEST(BinaryDecoder, SequenceNumberTravelsWithTheSample) {
  const Decoded d = decode(options_for(Format::binary), concat({kHmcFrame, kQmcFrame}));
  ASSERT_EQ(d.samples.size(), 2u);
  EXPECT_EQ(d.samples[0].sequence, 0x0102u);
  EXPECT_EQ(d.samples[1].sequence, 0xFFFFu);
}

TEST(BinaryDecoder, FrameSplitAtEveryOffsetDecodes) {
  const Bytes stream = concat({kHmcFrame, kQmcFrame, kHmcExtremesFrame});
  for (std::size_t split = 0; split <= stream.size(); ++split) {
    SCOPED_TRACE(split);
    auto decoder = make_decoder(options_for(Format::binary));
    std::vector<Sample> out;
    decoder->feed(stream.data(), split, out);
    decoder->feed(stream.data() + split, stream.size() - split, out);
    ASSERT_EQ(out.size(), 3u);
    EXPECT_EQ(out[0].x, 100);
    EXPECT_EQ(out[1].z, -12000);
    EXPECT_EQ(out[2].x, 2047);
    EXPECT_EQ(decoder->counters().bytes_discarded, 0u);
  }
}

TEST(BinaryDecoder, SequenceGapsAreCountedAcrossTheWrap) {
  Bytes stream;
  for (std::uint16_t seq :
       std::initializer_list<std::uint16_t>{65534, 65535, 0, 1}) {  // wraps: no gap
    const Bytes f = encoded(seq, MAGCAL_CHIP_HMC5883L, 1, 1, 2, 3);
    stream.insert(stream.end(), f.begin(), f.end());
  }
  EXPECT_EQ(decode(options_for(Format::binary), stream).counters.sequence_gaps, 0u);
  // 1 -> 4: 2 lost; 4 -> 65533: backwards; 65533 -> 2: 4 lost
  for (std::uint16_t seq : std::initializer_list<std::uint16_t>{4, 65533, 2}) {
    const Bytes f = encoded(seq, MAGCAL_CHIP_HMC5883L, 1, 1, 2, 3);
    stream.insert(stream.end(), f.begin(), f.end());
  }
  const Decoded d = decode(options_for(Format::binary), stream);
  EXPECT_EQ(d.counters.sequence_gaps, 2u + 4u);
  EXPECT_EQ(d.counters.sequence_restarts, 1u);
}

TEST(FrameEncoder, HeartbeatMatchesItsGoldenFrame) {
  Bytes frame(MAGCAL_FRAME_SIZE);
  EXPECT_EQ(magcal_heartbeat_encode(frame.data(), 7), MAGCAL_FRAME_SIZE);
  EXPECT_EQ(frame, kHeartbeatFrame);
}

TEST(BinaryDecoder, HeartbeatsAreCountedAndGiveNoSample) {
  const Decoded d = decode(options_for(Format::binary), kHeartbeatFrame);
  EXPECT_TRUE(d.samples.empty());
  EXPECT_EQ(d.counters.heartbeats, 1u);
  EXPECT_EQ(d.counters.frames_ok, 0u);
  EXPECT_EQ(d.counters.bad_header, 0u);
  EXPECT_EQ(d.counters.bytes_discarded, 0u);
}

TEST(BinaryDecoder, HeartbeatsBetweenReadingsNeitherGapNorRestart) {
  // A sensor unplugged after seq 6 and back at 7: heartbeats carry the next sequence, 7.
  Bytes stream = encoded(6, MAGCAL_CHIP_HMC5883L, 1, 1, 2, 3);
  for (int i = 0; i < 3; ++i)
    stream.insert(stream.end(), kHeartbeatFrame.begin(), kHeartbeatFrame.end());
  const Bytes next = encoded(7, MAGCAL_CHIP_QMC5883L, 0, 4, 5, 6);
  stream.insert(stream.end(), next.begin(), next.end());
  const Decoded d = decode(options_for(Format::binary), stream);
  ASSERT_EQ(d.samples.size(), 2u);
  EXPECT_EQ(d.counters.heartbeats, 3u);
  EXPECT_EQ(d.counters.sequence_gaps, 0u);
  EXPECT_EQ(d.counters.sequence_restarts, 0u);
}

TEST(BinaryDecoder, HeartbeatWithABadCrcIsABadCrc) {
  const Decoded d = decode(options_for(Format::binary), with_byte(kHeartbeatFrame, 15, 0x56));
  EXPECT_EQ(d.counters.heartbeats, 0u);
  EXPECT_EQ(d.counters.bad_crc, 1u);
}

TEST(BinaryDecoder, MicroteslaUsesTheFramesGain) {
  const Decoded hmc = decode(options_for(Format::binary, Units::microtesla), kHmcFrame);
  ASSERT_EQ(hmc.samples.size(), 1u);
  // gain 1: 1090 LSB/gauss, 1 gauss = 100 uT.
  EXPECT_DOUBLE_EQ(hmc.samples[0].x, 100 * 100.0 / 1090);
  EXPECT_DOUBLE_EQ(hmc.samples[0].y, -5 * 100.0 / 1090);
  EXPECT_DOUBLE_EQ(hmc.samples[0].z, 300 * 100.0 / 1090);
  const Decoded qmc = decode(options_for(Format::binary, Units::microtesla), kQmcFrame);
  ASSERT_EQ(qmc.samples.size(), 1u);
  EXPECT_DOUBLE_EQ(qmc.samples[0].z, -12000 * 100.0 / 12000);  // -1 gauss
  const Decoded extremes =
      decode(options_for(Format::binary, Units::microtesla), kHmcExtremesFrame);
  EXPECT_DOUBLE_EQ(extremes.samples.at(0).x, 2047 * 100.0 / 230);  // gain 7: 230 LSB/gauss
}

TEST(BinaryDecoder, AGainChangeMidStreamConvertsEachFrameByItsOwnGain) {
  // One field, 0.5 G along x, -0.25 G along z, read at four gains of two chips: the counts
  // differ frame to frame, the field handed on does not, in every physical unit.
  const Bytes stream = concat({encoded(1, MAGCAL_CHIP_HMC5883L, 1, 545, 0, -273),     // 1090
                               encoded(2, MAGCAL_CHIP_HMC5883L, 5, 195, 0, -98),      // 390
                               encoded(3, MAGCAL_CHIP_QMC5883L, 0, 6000, 0, -3000),   // 12000
                               encoded(4, MAGCAL_CHIP_QMC5883L, 1, 1500, 0, -750)});  // 3000
  struct Want {
    Units units;
    double x;  // 0.5 G in that unit
  };
  for (const Want want :
       {Want{Units::microtesla, 50}, Want{Units::gauss, 0.5}, Want{Units::milligauss, 500}}) {
    SCOPED_TRACE(to_string(want.units));
    const Decoded d = decode(options_for(Format::binary, want.units), stream);
    ASSERT_EQ(d.samples.size(), 4u);
    for (const Sample& s : d.samples) {
      // Rounding to whole counts: at 390 LSB/G one count is 0.26 % of 0.5 G.
      EXPECT_NEAR(s.x, want.x, want.x * 0.003);
      EXPECT_NEAR(s.z, -want.x / 2, want.x * 0.003);
    }
    EXPECT_EQ(d.samples[0].chip, Chip::hmc5883l);
    EXPECT_EQ(d.samples[3].chip, Chip::qmc5883l);
  }
  // counts: as sent.
  const Decoded raw = decode(options_for(Format::binary, Units::counts), stream);
  ASSERT_EQ(raw.samples.size(), 4u);
  EXPECT_EQ(raw.samples[1].x, 195);
  EXPECT_EQ(output_units(options_for(Format::binary, Units::gauss), Format::binary), Units::gauss);
}

TEST(BinaryDecoder, GainTablesFollowTheDatasheets) {
  const double hmc[8] = {1370, 1090, 820, 660, 440, 390, 330, 230};
  for (std::uint8_t code = 0; code < 8; ++code) {
    EXPECT_EQ(lsb_per_gauss(Chip::hmc5883l, code), hmc[code]);
  }
  EXPECT_FALSE(lsb_per_gauss(Chip::hmc5883l, 8));
  EXPECT_EQ(lsb_per_gauss(Chip::qmc5883l, 0), 12000);
  EXPECT_EQ(lsb_per_gauss(Chip::qmc5883l, 1), 3000);
  EXPECT_FALSE(lsb_per_gauss(Chip::qmc5883l, 2));
}

// A long stream of good frames with damage in between.
Bytes damaged_stream(std::uint64_t seed, std::vector<std::array<double, 3>>& sent_intact) {
  std::mt19937_64 rng(seed);
  Bytes stream;
  for (int i = 0; i < 3000; ++i) {
    const auto x = static_cast<std::int16_t>(static_cast<int>(rng() % 4000) - 2000);
    const auto y = static_cast<std::int16_t>(static_cast<int>(rng() % 4000) - 2000);
    const auto z = static_cast<std::int16_t>(static_cast<int>(rng() % 4000) - 2000);
    Bytes f = encoded(static_cast<std::uint16_t>(i), MAGCAL_CHIP_HMC5883L, 1, x, y, z);
    switch (rng() % 6) {
      case 0: {  // garbage burst before the frame
        const std::size_t n = 1 + rng() % 40;
        for (std::size_t k = 0; k < n; ++k) stream.push_back(static_cast<std::uint8_t>(rng()));
        sent_intact.push_back({double(x), double(y), double(z)});
        break;
      }
      case 1:  // corrupted byte (sync, header, payload or CRC)
        f[rng() % f.size()] ^= static_cast<std::uint8_t>(1 + rng() % 255);
        break;
      case 2:  // cut short
        f.resize(1 + rng() % 15);
        break;
      case 3:  // corrupted length byte
        f[3] = static_cast<std::uint8_t>(f[3] ^ (1 + rng() % 255));
        break;
      default:
        sent_intact.push_back({double(x), double(y), double(z)});
    }
    stream.insert(stream.end(), f.begin(), f.end());
  }
  return stream;
}

TEST(BinaryDecoder, WholeBytewiseAndRandomChunksDecodeIdentically) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    std::vector<std::array<double, 3>> sent;
    const Bytes stream = damaged_stream(seed, sent);
    const Decoded whole = decode(options_for(Format::binary), stream);
    const Decoded bytewise = decode(options_for(Format::binary), stream, 1);
    EXPECT_TRUE(same_samples(whole.samples, bytewise.samples));
    EXPECT_TRUE(same_counters(whole.counters, bytewise.counters));
    for (std::uint64_t chunk_seed = 0; chunk_seed < 5; ++chunk_seed) {
      const Decoded chunked = decode_random_chunks(options_for(Format::binary), stream, chunk_seed);
      EXPECT_TRUE(same_samples(whole.samples, chunked.samples));
      EXPECT_TRUE(same_counters(whole.counters, chunked.counters));
    }
  }
}

TEST(BinaryDecoder, EveryIntactFrameSurvivesTheDamageAroundIt) {
  // Dropping one byte and rescanning finds every intact frame however the damage before it
  // looked; nothing else decodes (a CRC false positive in this fixed stream would show here).
  std::vector<std::array<double, 3>> sent;
  const Bytes stream = damaged_stream(7, sent);
  const Decoded d = decode(options_for(Format::binary), stream);
  ASSERT_EQ(d.samples.size(), sent.size());
  for (std::size_t i = 0; i < sent.size(); ++i) {
    EXPECT_EQ(d.samples[i].x, sent[i][0]);
    EXPECT_EQ(d.samples[i].y, sent[i][1]);
    EXPECT_EQ(d.samples[i].z, sent[i][2]);
  }
  EXPECT_GT(d.counters.bad_crc, 0u);
  EXPECT_GT(d.counters.bad_header, 0u);
  EXPECT_GT(d.counters.sequence_gaps, 0u);
}

}  // namespace
}  // namespace magcal::protocol::testing
