// The `ascii` and `motioncal` decoders: golden lines, line ends, units, chunking.
#include <gtest/gtest.h>

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "decode_helpers.hpp"
#include "magcal/motioncal_format.hpp"

namespace magcal::protocol::testing {
namespace {

struct LineCase {
  const char* line;                             // without its line end
  std::optional<std::array<double, 3>> sample;  // nullopt: a bad line
};

// The golden lines of the ascii grammar: the decoder's and parse_ascii_line's one table.
const std::vector<LineCase>& golden_lines() {
  static const std::vector<LineCase> cases = {
      {"12,-5,300", {{12, -5, 300}}},
      {"12 -5 300", {{12, -5, 300}}},
      {"12, -5, 300", {{12, -5, 300}}},
      {"12\t-5\t300", {{12, -5, 300}}},
      {"12;-5;300", {{12, -5, 300}}},
      {"  12 -5 300  ", {{12, -5, 300}}},
      {"x=12 y=-5 z=300", {{12, -5, 300}}},
      {"x=12, y=-5, z=300", {{12, -5, 300}}},
      {"X:12 Y:-5 Z:300", {{12, -5, 300}}},
      {"X: 12  Y: -5  Z: 300  uT", {{12, -5, 300}}},
      {"mx=1 my=2 mz=3", {{1, 2, 3}}},
      {"magX: 1, magY: 2, magZ: 3", {{1, 2, 3}}},
      {"z=3 x=1 y=2", {{1, 2, 3}}},
      {"mag: 12, -5, 300", {{12, -5, 300}}},
      {"Mag 12 -5 300", {{12, -5, 300}}},
      {"mag: x=12 y=-5 z=300", {{12, -5, 300}}},
      {"1.5,-2.25,3e2", {{1.5, -2.25, 300}}},
      {"+1.5 -.5 0.", {{1.5, -0.5, 0}}},
      {"(12, -5, 300)", {{12, -5, 300}}},
      {"12 -5 300uT", {{12, -5, 300}}},
      // bad lines
      {"12,-5", std::nullopt},
      {"12,-5,300,7", std::nullopt},
      {"a,b,c", std::nullopt},
      {"x=1 x=2 z=3", std::nullopt},
      {"x=1 y=2 3", std::nullopt},
      {"x=1 2 3", std::nullopt},
      {"1 foo 2 3", std::nullopt},
      {"12,-5,3OO", std::nullopt},
      {"12abc,-5,300", std::nullopt},
      {"nan,1,2", std::nullopt},
      {"inf 1 2", std::nullopt},
      {"1e999,1,2", std::nullopt},
      {"1,2,3 uT 4", std::nullopt},
      {"12-5 300", std::nullopt},
      {"= 1 2 3", std::nullopt},
      {"Raw:1,2,3,4,5,6,7,8,9", std::nullopt},
      {"12,-5,300\x01", std::nullopt},
      {"12,-5,\xC2\xB5", std::nullopt},
  };
  return cases;
}

TEST(AsciiDecoder, GoldenLines) {
  for (const LineCase& c : golden_lines()) {
    SCOPED_TRACE(c.line);
    const Decoded d = decode(options_for(Format::ascii), bytes_of(std::string(c.line) + "\n"));
    if (c.sample) {
      ASSERT_EQ(d.samples.size(), 1u);
      EXPECT_DOUBLE_EQ(d.samples[0].x, (*c.sample)[0]);
      EXPECT_DOUBLE_EQ(d.samples[0].y, (*c.sample)[1]);
      EXPECT_DOUBLE_EQ(d.samples[0].z, (*c.sample)[2]);
      EXPECT_FALSE(d.samples[0].sequence.has_value());
      EXPECT_EQ(d.counters.bad_lines, 0u);
    } else {
      EXPECT_EQ(d.samples.size(), 0u);
      EXPECT_EQ(d.counters.bad_lines, 1u);
      EXPECT_EQ(d.counters.bytes_discarded, std::string(c.line).size());
    }
  }
}

// `magcal fit` reads labelled lines with parse_ascii_line: it must take what the decoder takes.
TEST(AsciiDecoder, ParseAsciiLineTakesTheLinesTheDecoderTakes) {
  for (const LineCase& c : golden_lines()) {
    SCOPED_TRACE(c.line);
    EXPECT_EQ(parse_ascii_line(c.line), c.sample);
  }
  EXPECT_EQ(parse_ascii_line(std::string(kMaxLineBytes - 6, ' ') + "1 2 3"),
            (std::array<double, 3>{1, 2, 3}));
  EXPECT_EQ(parse_ascii_line(std::string(kMaxLineBytes - 4, ' ') + "1 2 3"), std::nullopt);
}

TEST(AsciiDecoder, LineEndsCrLfAndCrlfAreAllLines) {
  for (const char* end : {"\n", "\r", "\r\n"}) {
    SCOPED_TRACE(end);
    std::string text;
    for (int i = 0; i < 3; ++i) text += std::to_string(i) + ",2,3" + end;
    const Decoded d = decode(options_for(Format::ascii), bytes_of(text));
    ASSERT_EQ(d.samples.size(), 3u);
    EXPECT_EQ(d.samples[2].x, 2);
    EXPECT_EQ(d.counters.bad_lines, 0u);
  }
  // A last line without its end is not a sample yet.
  EXPECT_EQ(decode(options_for(Format::ascii), bytes_of("1,2,3\n4,5,6")).samples.size(), 1u);
}

// A bad line is kept by its number as an editor shows it (CRLF one line end), with its reason,
// whatever the chunking and under auto as under ascii; so is the first with more than three
// numbers, a CSV of more columns.
TEST(AsciiDecoder, TheFirstBadLineAndTheFirstWideOneAreKeptWithTheirReasons) {
  const Bytes stream =
      bytes_of("ax,ay,az,gx,gy,gz,mx,my,mz\r\n1 2 3\r\n0.1,0,9.8,0,0,0,300,-20,5\r\n4 5\r\n");
  for (const Format format : {Format::ascii, Format::automatic}) {
    for (const std::size_t chunk : {std::size_t{0}, std::size_t{1}, std::size_t{7}}) {
      SCOPED_TRACE(std::to_string(chunk));
      auto decoder = make_decoder(options_for(format));
      std::vector<Sample> samples;
      for (std::size_t i = 0; i < stream.size(); i += chunk == 0 ? stream.size() : chunk)
        decoder->feed(stream.data() + i,
                      std::min(chunk == 0 ? stream.size() : chunk, stream.size() - i), samples);
      const BadLines bad = decoder->bad_lines();
      ASSERT_TRUE(bad.first);
      EXPECT_EQ(describe(*bad.first), "line 1: no number on it (a header or a message)");
      ASSERT_TRUE(bad.first_wide);
      EXPECT_EQ(describe(*bad.first_wide), "line 3: 9 numbers, where a line holds 3 (x, y, z)");
      EXPECT_EQ(decoder->counters().bad_lines, 3u);
    }
  }
  const auto noisy = make_decoder(options_for(Format::ascii));
  std::vector<Sample> samples;
  const Bytes line = bytes_of("1 2 3\n1 \x01 2 3\n");
  noisy->feed(line.data(), line.size(), samples);
  ASSERT_TRUE(noisy->bad_lines().first);
  EXPECT_EQ(describe(*noisy->bad_lines().first),
            "line 2: a byte 0x01 outside printable ASCII (noise, or a binary stream)");
  EXPECT_FALSE(noisy->bad_lines().first_wide);
}

TEST(AsciiDecoder, OverflowValueOfTheChipIsDropped) {
  const Decoded hmc = decode(options_for(Format::ascii), bytes_of("-4096,1,2\n1,2,3\n"));
  EXPECT_EQ(hmc.samples.size(), 1u);
  EXPECT_EQ(hmc.counters.overflow, 1u);
  const Decoded qmc = decode(options_for(Format::ascii, Units::counts, Chip::qmc5883l),
                             bytes_of("-4096,1,2\n1,32767,3\n"));
  EXPECT_EQ(qmc.samples.size(), 1u);
  EXPECT_EQ(qmc.counters.overflow, 1u);
}

// 1e308 is a finite double, but 1e308 gauss is 1e311 mG: a line the conversion takes out of the
// doubles is bad (a sample of inf would make every fit of the session refuse its input).
TEST(AsciiDecoder, AReadingThatConvertsBeyondADoubleIsABadLine) {
  DecoderOptions options = options_for(Format::ascii, Units::milligauss);
  options.text_units = Units::gauss;
  const std::string bad = "1e308 1e308 1e308\n0,0,-1e306\n";
  const Decoded d = decode(options, bytes_of(bad + "0.25,-0.5,1e300\n"));
  ASSERT_EQ(d.samples.size(), 1u);
  EXPECT_DOUBLE_EQ(d.samples[0].x, 250);
  EXPECT_DOUBLE_EQ(d.samples[0].y, -500);
  EXPECT_DOUBLE_EQ(d.samples[0].z, 1e303);
  EXPECT_EQ(d.counters.bad_lines, 2u);
  EXPECT_EQ(d.counters.bytes_discarded, bad.size() - 2);  // the line ends are not discarded
  EXPECT_EQ(d.counters.frames_ok, 1u);
}

TEST(AsciiDecoder, LineOfExactlyTheLimitIsKeptOneMoreIsNot) {
  std::string line = "1,2,3";
  line += std::string(kMaxLineBytes - line.size() - 2, ' ') + "uT";
  ASSERT_EQ(line.size(), kMaxLineBytes);
  EXPECT_EQ(decode(options_for(Format::ascii), bytes_of(line + "\n")).samples.size(), 1u);
  const Decoded longer = decode(options_for(Format::ascii), bytes_of(line + " \n1,2,3\n"));
  EXPECT_EQ(longer.samples.size(), 1u);
  EXPECT_EQ(longer.counters.bad_lines, 1u);
}

TEST(MotionCalDecoder, GoldenLines) {
  const std::vector<LineCase> cases = {
      {"Raw:1,2,3,4,5,6,-100,200,-300", {{-100, 200, -300}}},
      {"Raw:-8,8192,0,0,-16,3,452,-17,1999", {{452, -17, 1999}}},
      {"Raw: 1, 2, 3, 4, 5, 6, 7, 8, 9", {{7, 8, 9}}},
      {"Raw:1,2,3", std::nullopt},
      {"Raw:1,2,3,4,5,6,7,8,9,10", std::nullopt},
      {"Raw:1,2,3,4,5,6,7,8,", std::nullopt},
      {"Raw:1,2,3,4,5,6,7.5,8,9", std::nullopt},
      {"Raw:1,2,3,4,5,6,7,8,+-9", std::nullopt},
      {"raw:1,2,3,4,5,6,7,8,9", std::nullopt},
      {"1,2,3", std::nullopt},
  };
  for (const LineCase& c : cases) {
    SCOPED_TRACE(c.line);
    const Decoded d =
        decode(options_for(Format::motioncal), bytes_of(std::string(c.line) + "\r\n"));
    if (c.sample) {
      ASSERT_EQ(d.samples.size(), 1u);
      EXPECT_EQ(d.samples[0].x, (*c.sample)[0]);
      EXPECT_EQ(d.samples[0].y, (*c.sample)[1]);
      EXPECT_EQ(d.samples[0].z, (*c.sample)[2]);
    } else {
      EXPECT_EQ(d.samples.size(), 0u);
      EXPECT_EQ(d.counters.bad_lines, 1u);
    }
  }
}

TEST(MotionCalDecoder, UniAndCalLinesAreIgnoredNotBad) {
  const Decoded d = decode(options_for(Format::motioncal),
                           bytes_of("Uni:0.01,-0.02,9.81,0.00,0.00,0.00,45.20,-1.70,19.99\r\n"
                                    "Cal1:0,0,0,0,0,0,0,0,0,0\r\n"
                                    "Raw:0,0,8192,0,0,0,452,-17,1999\r\n"));
  ASSERT_EQ(d.samples.size(), 1u);
  EXPECT_EQ(d.counters.bad_lines, 0u);
  EXPECT_EQ(d.counters.lines_ignored, 2u);  // Uni: and Cal1: (empty lines are not counted)
}

TEST(MotionCalDecoder, FieldsAreTenthsOfMicrotesla) {
  // MotionCal sketches print int(uT * 10).
  const Decoded d = decode(options_for(Format::motioncal, Units::microtesla),
                           bytes_of("Raw:0,0,8192,0,0,0,452,-17,1999\n"));
  ASSERT_EQ(d.samples.size(), 1u);
  EXPECT_DOUBLE_EQ(d.samples[0].x, 45.2);
  EXPECT_DOUBLE_EQ(d.samples[0].y, -1.7);
  EXPECT_DOUBLE_EQ(d.samples[0].z, 199.9);
}

TEST(MotionCalDecoder, ItsFormatIsMotionCalsOwn) {
  // PJRC MotionCal, imuread.h: "#define UT_PER_COUNT 0.1F"; serialdata.c reads "Raw:" lines of
  // nine integers, the magnetometer last (raw_data: data[6..8]).
  EXPECT_EQ(kMotionCalRawPerMicrotesla, 1 / 0.1);
  EXPECT_EQ(kMotionCalRawFields, 9u);
  EXPECT_EQ(kMotionCalRawFirstMagnetometerField, 6u);
}

TEST(MotionCalDecoder, TenthsAreDividedSoUtAreTheNearestDoubles) {
  // -51 * 0.1 is -5.1000000000000005; -51 / 10 is the double written "-5.1", as `magcal fit`
  // reads the same line.
  const Decoded d = decode(options_for(Format::motioncal, Units::microtesla),
                           bytes_of("Raw:0,0,8192,0,0,0,-51,203,-412\n"));
  ASSERT_EQ(d.samples.size(), 1u);
  EXPECT_EQ(d.samples[0].x, -5.1);
  EXPECT_EQ(d.samples[0].y, 20.3);
  EXPECT_EQ(d.samples[0].z, -41.2);
  const Decoded mg = decode(options_for(Format::motioncal, Units::milligauss),
                            bytes_of("Raw:0,0,8192,0,0,0,-51,203,-412\n"));
  ASSERT_EQ(mg.samples.size(), 1u);
  EXPECT_DOUBLE_EQ(mg.samples[0].x, -51);
  EXPECT_DOUBLE_EQ(mg.samples[0].z, -412);
}

TEST(TextDecoders, ChunkingDoesNotChangeTheResult) {
  std::string ascii, motioncal;
  for (int i = 0; i < 400; ++i) {
    ascii +=
        "X:" + std::to_string(i) + " Y:-5 Z:" + std::to_string(3 * i) + (i % 2 ? "\r\n" : "\n");
    motioncal += "Raw:0,0,8192,0,0,0," + std::to_string(i) + ",1,-" + std::to_string(i) + "\r\n";
    if (i % 17 == 0) {
      ascii += "garbage \xFF line\n" + std::string(300, '9') + "\n";
      motioncal += "Uni:1,2\r\n" + std::string(700, 'R') + "\r\n";
    }
  }
  for (auto [format, text] : {std::pair{Format::ascii, ascii}, {Format::motioncal, motioncal}}) {
    SCOPED_TRACE(to_string(format));
    const Bytes stream = bytes_of(text);
    const Decoded whole = decode(options_for(format), stream);
    EXPECT_EQ(whole.samples.size(), 400u);
    EXPECT_GT(whole.counters.bad_lines, 0u);
    const Decoded bytewise = decode(options_for(format), stream, 1);
    EXPECT_TRUE(same_samples(whole.samples, bytewise.samples));
    EXPECT_TRUE(same_counters(whole.counters, bytewise.counters));
    for (std::uint64_t seed = 0; seed < 5; ++seed) {
      const Decoded chunked = decode_random_chunks(options_for(format), stream, seed, 300);
      EXPECT_TRUE(same_samples(whole.samples, chunked.samples));
      EXPECT_TRUE(same_counters(whole.counters, chunked.counters));
    }
  }
}

TEST(TextDecoders, LineSplitAtEveryOffsetDecodes) {
  const Bytes stream = bytes_of("x=1.25 y=-2 z=3\r\nRaw:0,0,0,0,0,0,4,5,6\r\n7 8 9\n");
  for (std::size_t split = 0; split <= stream.size(); ++split) {
    auto decoder = make_decoder(options_for(Format::ascii));
    std::vector<Sample> out;
    decoder->feed(stream.data(), split, out);
    decoder->feed(stream.data() + split, stream.size() - split, out);
    ASSERT_EQ(out.size(), 2u) << split;
    EXPECT_EQ(out[0].x, 1.25);
    EXPECT_EQ(out[1].z, 9);
    EXPECT_EQ(decoder->counters().bad_lines, 1u);
  }
}

}  // namespace
}  // namespace magcal::protocol::testing
