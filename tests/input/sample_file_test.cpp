// The sample-file reader: table-driven, each row a file's text and what the reader must make
// of it.
#include <bit>
#include <cstdint>
#include <cstdlib>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "magcal/input/sample_file.hpp"

namespace magcal::input {
namespace {

struct ReadCase {
  const char* legend;
  const char* text;
  std::vector<std::string> columns;
  std::vector<Eigen::Vector3d> expected;
};

SampleFile read(const std::string& text, const std::vector<std::string>& columns = {},
                bool skip_bad = false) {
  std::istringstream in(text);
  // Built in one go: assigning the columns to a default-made options set off aarch64 g++ 12's
  // -Wnull-dereference inside the vector's copy-assignment (a false positive; amd64's is quiet).
  const SampleFileOptions options{columns, skip_bad};
  return read_sample_file(in, options);
}

TEST(SampleFile, ReadsTheSeparatorsAndNumberFormatsOfTheTable) {
  const std::vector<ReadCase> cases = {
      {"whitespace", "1 2 3\n4 5 6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"tabs and runs of spaces", "1\t 2    3\n\t4 5\t6\t\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"commas", "1,2,3\n4,5,6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"comma and space", "1, 2, 3\n4 ,5 , 6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"CRLF line ends", "1,2,3\r\n4,5,6\r\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"no final newline", "1 2 3\n4 5 6", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"comments and blank lines",
       "# sensor A\n\n  # indented comment\n1 2 3\n\n   \n4 5 6\n",
       {},
       {{1, 2, 3}, {4, 5, 6}}},
      {"negative ints and floats",
       "-163 64 1\n0.25 -1.5e-3 +7\n",
       {},
       {{-163, 64, 1}, {0.25, -1.5e-3, 7}}},
      {"header skipped", "x,y,z\n1,2,3\n", {}, {{1, 2, 3}}},
      {"columns by index", "9 1 2 3 8\n9 4 5 6 8\n", {"2", "3", "4"}, {{1, 2, 3}, {4, 5, 6}}},
      {"columns by index, reordered", "1 2 3\n", {"3", "1", "2"}, {{3, 1, 2}}},
      {"columns by name",
       "ax,ay,az,mx,my,mz\n0,0,1,0.1,0.2,0.3\n",
       {"mx", "my", "mz"},
       {{0.1, 0.2, 0.3}}},
      {"names and indices mixed", "t,mx,my,mz\n5,1,2,3\n", {"mx", "3", "mz"}, {{1, 2, 3}}},
      {"default: first three numeric columns",
       "time,x,y,z\nnoon,1,2,3\nnoon,4,5,6\n",
       {},
       {{1, 2, 3}, {4, 5, 6}}},
      {"unselected junk is not checked",
       "1,2,3,junk\n4,5,6,\n",
       {"1", "2", "3"},
       {{1, 2, 3}, {4, 5, 6}}},
  };
  for (const ReadCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const SampleFile file = read(c.text, c.columns);
    ASSERT_EQ(file.samples.size(), c.expected.size());
    for (std::size_t i = 0; i < c.expected.size(); ++i) {
      EXPECT_EQ(file.samples[i], c.expected[i]) << "sample " << i;
    }
    EXPECT_EQ(file.skipped_lines, 0u);
  }
}

// The reader's short-decimal fast path must give libc's strtod's double, to the bit (the sign of
// a zero too), on both sides of its 15-digit limit, with leading zeros and without a fraction.
TEST(SampleFile, ReadsEveryPlainDecimalToTheBitAsStrtodDoes) {
  std::mt19937_64 random(15);
  const auto digits = [&random](int count) {
    std::string out;
    for (int i = 0; i < count; ++i) out += static_cast<char>('0' + random() % 10);
    return out;
  };
  std::string text;
  std::vector<double> expected;
  for (int line = 0; line < 20000; ++line) {
    for (int axis = 0; axis < 3; ++axis) {
      const int whole = 1 + static_cast<int>(random() % 17);
      const int fraction = static_cast<int>(random() % 18);
      std::string number = (random() % 2 != 0 ? "-" : "") + digits(whole);
      if (fraction > 0) number += "." + digits(fraction);
      if (random() % 16 == 0) number = random() % 2 != 0 ? "-0.00" : "0";
      text += number + (axis < 2 ? " " : "\n");
      expected.push_back(std::strtod(number.c_str(), nullptr));
    }
  }
  const SampleFile file = read_sample_text(text, SampleFileOptions{});
  ASSERT_EQ(file.samples.size() * 3, expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const double got = file.samples[i / 3](static_cast<Eigen::Index>(i % 3));
    ASSERT_EQ(std::bit_cast<std::uint64_t>(got), std::bit_cast<std::uint64_t>(expected[i]))
        << "number " << i << ": " << got << " against " << expected[i];
  }
}

// A data line after the first is read by a one-scan path that hands any line it does not fully
// understand to the general reader; the first line always goes the general way, and sets the
// field count the others must have. So each random line, read as the first and again as the
// second (after itself), must give the same sample, or the same error, or be skipped alike: the
// fast path changes nothing it reads. And a line the general way refuses or skips as the first
// is never a sample after another data line ("0,0,0,0,0").
TEST(SampleFile, ReadsADataLineAsTheFirstLineIsRead) {
  std::mt19937_64 random(5883);
  const auto pick = [&random](const std::vector<std::string>& from) {
    return from[random() % from.size()];
  };
  const auto number = [&random] {
    std::string out = random() % 3 == 0 ? "-" : "";
    const int whole = 1 + static_cast<int>(random() % 17);
    for (int i = 0; i < whole; ++i) out += static_cast<char>('0' + random() % 10);
    if (random() % 2 != 0) {
      out += '.';
      const int fraction = static_cast<int>(random() % 5);  // 0: "12." is not a plain decimal
      for (int i = 0; i < fraction; ++i) out += static_cast<char>('0' + random() % 10);
    }
    return out;
  };
  const std::vector<std::string> odd_fields = {
      "",     ".5",  "+4", "1e3", "-",  "nan",   "inf",          "1e999", "x",  "mx",   "1:2",
      "12.x", "--1", "#",  "{",   "->", "Raw:1", "12:01:02.345", "0x10",  "1,", "-0.00"};
  const std::vector<std::string> separators = {",", " ", "\t", " , ", ",,", ", ", " ,", "\t,\t"};
  const std::vector<std::string> edges = {"", " ", "\t", "\r", ",", " \r"};
  const std::vector<std::vector<std::string>> column_sets = {
      {"1", "2", "3"}, {"2", "4", "3"}, {"5", "1", "3"}, {"3", "4", "5"}};
  const auto strip_line_number = [](const std::string& message) {
    const auto colon = message.find(": ");
    return message.starts_with("line ") ? message.substr(colon + 2) : message;
  };
  int fast_candidates = 0;
  for (int round = 0; round < 6000; ++round) {
    std::string line = pick(edges);
    const int fields = static_cast<int>(random() % 7);
    for (int f = 0; f < fields; ++f) {
      if (f > 0) line += pick(separators);
      line += random() % 6 == 0 ? pick(odd_fields) : number();
    }
    line += pick(edges);
    if (random() % 20 == 0) line = "12:01:02.345 -> " + line;
    if (random() % 20 == 0) line = "Raw:" + line;
    if (random() % 30 == 0) line = "# " + line;
    const std::vector<std::string>& columns = column_sets[random() % column_sets.size()];
    SCOPED_TRACE("line '" + line + "', columns " + columns[0] + "," + columns[1] + "," +
                 columns[2]);
    for (const bool skip_bad : {false, true}) {
      std::optional<SampleFile> alone;
      std::optional<SampleFile> twice;
      std::optional<SampleFile> after_other;
      std::string alone_error;
      std::string twice_error;
      std::string after_other_error;
      try {
        alone = read(line + "\n", columns, skip_bad);
      } catch (const SampleFileError& e) {
        alone_error = strip_line_number(e.what());
      }
      try {
        twice = read(line + "\n" + line + "\n", columns, skip_bad);
      } catch (const SampleFileError& e) {
        twice_error = strip_line_number(e.what());
      }
      try {
        after_other = read("0,0,0,0,0\n" + line + "\n", columns, skip_bad);
      } catch (const SampleFileError& e) {
        after_other_error = e.what();
      }
      // As a first line, a line with few numbers is a header or metadata, not a bad sample.
      if (alone && (alone->header || alone->ignored_lines > 0)) continue;
      ++fast_candidates;
      ASSERT_EQ(alone_error, twice_error);
      // Decimal commas on the first data line are the file's error even with skip_bad; on a
      // later line they are that line's, which skip_bad skips.
      const bool decimal_commas = alone_error.find("decimal commas") != std::string::npos;
      if ((!alone || alone->samples.empty()) && !decimal_commas) {
        EXPECT_TRUE(!after_other || after_other->samples.size() == 1) << after_other_error;
        EXPECT_EQ(alone.has_value(), after_other.has_value()) << after_other_error;
      }
      if (!alone) continue;
      ASSERT_TRUE(twice);
      ASSERT_EQ(twice->samples.size(), 2 * alone->samples.size());
      EXPECT_EQ(twice->skipped_lines, 2 * alone->skipped_lines);
      EXPECT_EQ(twice->ignored_lines, 2 * alone->ignored_lines);
      if (!alone->samples.empty()) {
        for (Eigen::Index axis = 0; axis < 3; ++axis) {
          ASSERT_EQ(std::bit_cast<std::uint64_t>(twice->samples[1](axis)),
                    std::bit_cast<std::uint64_t>(alone->samples[0](axis)));
        }
      }
    }
  }
  EXPECT_GT(fast_candidates, 6000);  // most lines were compared, not skipped as headers
}

// The one-scan path loads 8 bytes at a time, past a line's end into whatever the buffer held
// before: a last line without a newline, after a buffer's worth of digits, must still end at
// its own end. Its leading blanks move its end across the 24 phases of the old lines.
TEST(SampleFile, ALastLineEndsAtItsEndWhateverTheBufferHeldBefore) {
  const std::string line = "1111111 1111111 1111111\n";  // 24 bytes, 21 of them digits
  std::string lines;
  while (lines.size() < 2 * kMaxLineBytes) lines += line;
  for (std::size_t blanks = 0; blanks < line.size(); ++blanks) {
    const std::string text = lines + std::string(blanks, ' ') + "2 3.5 -4";
    SCOPED_TRACE(std::to_string(blanks) + " leading blanks");
    for (const bool as_stream : {false, true}) {
      const SampleFile file = as_stream ? read(text) : read_sample_text(text, SampleFileOptions{});
      ASSERT_EQ(file.samples.size(), lines.size() / line.size() + 1);
      EXPECT_EQ(file.samples.back(), Eigen::Vector3d(2, 3.5, -4));
      EXPECT_EQ(file.samples.front(), Eigen::Vector3d(1111111, 1111111, 1111111));
    }
  }
}

// The one-scan path finds a number's end and its point from one 8-byte load: each token in
// each column of a later line must give what the general path gives that line (the same
// sample to the bit, or the same error), and a number strtod's double. The general path is
// made to read it by a serial-monitor timestamp before it, which the one-scan path leaves to
// it and which the general path drops. The tokens sit at the edges of that load: a point at
// each place, fractions with leading zeros, 7 and 8 bytes, two points, '/', signs, exponents.
TEST(SampleFile, ReadsEachNumberAtTheEdgesOfItsLoadAsTheGeneralPathDoes) {
  const std::vector<std::string> tokens = {
      "0",        "7",         "-0",         "-0.00",   "1.05",     "1.005",    "0.0001",
      "-261.42",  "123456.7",  "1.234567",   "1234567", "-1234567", "12345678", "1234.567",
      "12345.67", "1.2345678", "9.99999999", "0000001", "00.5",     "1.2.3",    "1..2",
      "12.",      ".5",        "-.5",        "-",       "--1",      "+7",       "1/2",
      "1.2/",     "1e3",       "-1.5e-3",    "1.0e+2",  "12.3x",    "1:2",      "0x10",
      "5.",       "3.-1",      "1.5-"};
  const std::vector<std::string> separators = {" ", "\t", ",", " , ", "  "};
  const std::vector<std::string> ends = {"", "\r", " ", "\t", ","};
  const auto read_or_error = [](const std::string& text, std::string& error) {
    std::optional<SampleFile> file;
    try {
      file = read_sample_text(text, SampleFileOptions{});
    } catch (const SampleFileError& e) {
      error = e.what();
    }
    return file;
  };
  int compared_with_strtod = 0;
  for (const std::string& token : tokens) {
    for (std::size_t column = 0; column < 3; ++column) {
      for (const std::string& separator : separators) {
        for (const std::string& end : ends) {
          std::vector<std::string> fields = {"-3.25", "40.16", "7"};
          fields[column] = token;
          const std::string line = fields[0] + separator + fields[1] + separator + fields[2] + end;
          // Without a newline too: the last line ends at the zeroed slack, not at a '\n'.
          for (const std::string& last : {std::string("\n"), std::string()}) {
            SCOPED_TRACE("line '" + line + "'" + (last.empty() ? ", last" : ""));
            const std::string first = "0 0 0" + end + "\n";
            std::string fast_error;
            std::string general_error;
            const auto fast = read_or_error(first + line + last, fast_error);
            const auto general =
                read_or_error(first + "12:01:02.345 -> " + line + last, general_error);
            ASSERT_EQ(fast_error, general_error);
            ASSERT_EQ(fast.has_value(), general.has_value());
            if (!fast) continue;
            ASSERT_EQ(fast->samples.size(), general->samples.size());
            ASSERT_EQ(fast->skipped_lines, general->skipped_lines);
            if (fast->samples.size() < 2) continue;
            for (Eigen::Index axis = 0; axis < 3; ++axis) {
              ASSERT_EQ(std::bit_cast<std::uint64_t>(fast->samples[1](axis)),
                        std::bit_cast<std::uint64_t>(general->samples[1](axis)));
            }
            const double expected = std::strtod(token.c_str(), nullptr);
            const auto axis = static_cast<Eigen::Index>(column);
            ASSERT_EQ(std::bit_cast<std::uint64_t>(fast->samples[1](axis)),
                      std::bit_cast<std::uint64_t>(expected));
            ++compared_with_strtod;
          }
        }
      }
    }
  }
  EXPECT_GT(compared_with_strtod, 1000);  // most tokens are numbers the fit takes
}

// A line torn across two reads of the reader's buffer is moved to its front and read whole:
// at each of a line's phases across the buffer's end, the torn line gives its sample.
TEST(SampleFile, ALineTornAcrossTheBuffersEndIsReadWhole) {
  const std::string torn = "-261.42\t-75.88, 16.77\r";
  for (std::size_t phase = 0; phase <= torn.size() + 1; ++phase) {
    SCOPED_TRACE(std::to_string(phase) + " bytes of the line before the buffer's end");
    // Lines of "1 2 3" padded with blanks up to kMaxLineBytes - phase bytes, then the torn line.
    std::string text;
    const std::size_t before = kMaxLineBytes - phase;
    while (text.size() + 12 < before) text += "1 2 3\n";
    text += std::string(before - text.size() - 6, ' ') + "1 2 3\n";
    ASSERT_EQ(text.size(), before);
    text += torn + "\n4.5 5.5 -6.5\n";
    for (const bool as_stream : {false, true}) {
      const SampleFile file = as_stream ? read(text) : read_sample_text(text, SampleFileOptions{});
      ASSERT_GE(file.samples.size(), 2u);
      EXPECT_EQ(file.samples[file.samples.size() - 2], Eigen::Vector3d(-261.42, -75.88, 16.77));
      EXPECT_EQ(file.samples.back(), Eigen::Vector3d(4.5, 5.5, -6.5));
      EXPECT_EQ(file.skipped_lines, 0u);
    }
  }
}

TEST(SampleFile, KeepsTheHeaderNamesAndTheChosenColumns) {
  const SampleFile file = read("# log\nax,ay,az,mx,my,mz\n0,0,1,0.1,0.2,0.3\n", {"mx", "my", "mz"});
  ASSERT_TRUE(file.header.has_value());
  EXPECT_EQ(*file.header, (std::vector<std::string>{"ax", "ay", "az", "mx", "my", "mz"}));
  EXPECT_EQ(file.columns, (std::array<std::size_t, 3>{3, 4, 5}));

  const SampleFile with_bom = read("\xEF\xBB\xBFmx,my,mz\n1,2,3\n", {"mx", "my", "mz"});
  EXPECT_EQ(with_bom.samples.at(0), Eigen::Vector3d(1, 2, 3));

  const SampleFile no_header = read("1 2 3\n");
  EXPECT_FALSE(no_header.header.has_value());
}

struct BadCase {
  const char* legend;
  const char* text;
  std::vector<std::string> columns;
  std::size_t line;          // the line the error must name
  const char* message_part;  // what the message must say
};

TEST(SampleFile, NamesTheLineAndTheProblemOfAMalformedLine) {
  const std::vector<BadCase> cases = {
      {"not a number", "1 2 3\n4 5 6\n1 abc 3\n", {}, 3, "line 3: field 2 'abc' is not a number"},
      {"too few fields", "1 2 3\n4 5\n", {}, 2, "line 2: too few fields (2)"},
      {"NaN", "# c\n1 2 3\nnan 2 3\n", {}, 3, "line 3: field 1 'nan' is not a finite number"},
      {"NaN upper case", "1 2 3\n1 2 NaN\n", {}, 2, "field 3 'NaN' is not a finite number"},
      {"Inf", "1 2 3\n1 inf 3\n", {}, 2, "field 2 'inf' is not a finite number"},
      {"-Infinity", "1 2 3\n1 2 -Infinity\n", {}, 2, "field 3 '-Infinity' is not a finite"},
      {"out of range", "1 2 3\n1 2 1e999\n", {}, 2, "field 3 '1e999' is out of range"},
      {"trailing junk in a number", "1 2 3\n1 2 3x\n", {}, 2, "field 3 '3x' is not a number"},
      {"empty field", "1,2,3\n1,,3\n", {}, 2, "line 2: field 2 is empty"},
      {"column beyond the line",
       "1 2 3 4\n1 2 3\n",
       {"2", "3", "4"},
       2,
       "line 2: column 4 is beyond the line's 3 fields"},
      {"first line junk", "1 abc 3\n1 2 3\n", {}, 1, "line 1: only 2 of its fields are numbers"},
      {"NaN as first line", "nan nan nan\n1 2 3\n", {}, 1, "line 1: field 1 'nan' is not a finite"},
  };
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.legend);
    try {
      read(c.text, c.columns);
      ADD_FAILURE() << "no error for: " << c.text;
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), c.line);
      EXPECT_NE(std::string(error.what()).find(c.message_part), std::string::npos)
          << "message: " << error.what();
    }
  }
}

// A bad line holding control bytes (a binary capture read as text) says so, and is marked for
// the command to name the pipe that decodes it (no command name here: several read files); a bad
// line of text is not.
TEST(SampleFile, ABadLineOfControlBytesNamesABinaryCaptureAndIsMarkedForThePipe) {
  using namespace std::string_literals;  // the lines hold NUL bytes
  const std::string hint = "this looks like a binary capture of the bridge";
  // The second as magcal-sim's capture: line 1 is taken for a header, line 2 is too short.
  for (const std::string& text :
       {"1 2 3\n\xa5\x5a\x00\x01 \x34\x01\n"s, "\xa5\x5a\x01\n\x00\x00\x00\x01\n"s}) {
    try {
      read(text);
      ADD_FAILURE() << "no error";
    } catch (const SampleFileError& error) {
      EXPECT_NE(std::string(error.what()).find(hint), std::string::npos) << error.what();
      EXPECT_EQ(std::string(error.what()).find("magcal"), std::string::npos) << error.what();
      EXPECT_TRUE(error.binary_capture()) << error.what();
      EXPECT_EQ(error.line(), 2u) << error.what();
    }
  }
  try {
    read("1 2 3\n4\tfive 6\n");
    ADD_FAILURE() << "no error";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(std::string(error.what()).find("binary"), std::string::npos) << error.what();
    EXPECT_FALSE(error.binary_capture()) << error.what();
  }
}

TEST(SampleFile, SkipBadSkipsAndCountsMalformedLines) {
  const SampleFile file =
      read("x y z\n1 2 3\n1 abc 3\n4 5\nnan 1 1\n\n# note\n4 5 6\n1 2 1e999\n7 8 9\n", {}, true);
  ASSERT_EQ(file.samples.size(), 3u);
  EXPECT_EQ(file.samples[2], Eigen::Vector3d(7, 8, 9));
  EXPECT_EQ(file.skipped_lines, 4u);  // abc, too few, nan, 1e999; not the comment or blank
}

TEST(SampleFile, SkipBadAlsoSkipsABadFirstDataLineBeforeChoosingColumns) {
  const SampleFile file = read("1 abc\n1 2 3\n", {}, true);
  ASSERT_EQ(file.samples.size(), 1u);
  EXPECT_EQ(file.skipped_lines, 1u);
}

// One line of another width among the data lines is not a sample of the same columns: on the
// fast path (plain numbers, the line's first fields are fine) as on the general one.
TEST(SampleFile, ALineWithAnotherFieldCountThanTheFirstDataLineIsBad) {
  for (const char* odd : {"7 8 9 10 11 12", "7 8 9 x", "7,8,9,", "12:01:02.345 -> 7 8 9 10"}) {
    SCOPED_TRACE(odd);
    const std::string text = "1 2 3\n4 5 6\n" + std::string(odd) + "\n1 1 1\n";
    try {
      read(text);
      ADD_FAILURE() << "no error";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), 3u);
      EXPECT_NE(std::string(error.what()).find("line 3: "), std::string::npos) << error.what();
      EXPECT_NE(std::string(error.what()).find("fields where the data lines have 3 (as line 1"),
                std::string::npos)
          << error.what();
    }
    const SampleFile skipped = read(text, {}, true);
    EXPECT_EQ(skipped.samples.size(), 3u);
    EXPECT_EQ(skipped.skipped_lines, 1u);
  }
  // Selected columns do not change the rule: the line has fields the others have not.
  const SampleFile wide = read("1 2 3 4\n5 6 7 8\n9 9 9 9 9\n", {"1", "2", "3"}, true);
  EXPECT_EQ(wide.samples.size(), 2u);
  EXPECT_EQ(wide.skipped_lines, 1u);
}

TEST(SampleFile, DecimalCommasBetweenBlanksAreNamedNotReadAsSixColumns) {
  for (const char* text : {"1,5 2,5 3,5\n4,5 5,5 6,5\n", "# log\nmx my mz\n-1,5\t2 3,25\n"}) {
    SCOPED_TRACE(text);
    for (const bool skip_bad : {false, true}) {
      try {
        read(text, {}, skip_bad);
        ADD_FAILURE() << "no error";
      } catch (const SampleFileError& error) {
        EXPECT_NE(std::string(error.what()).find("decimal commas"), std::string::npos)
            << error.what();
      }
    }
  }
  // Commas as separators stay separators.
  EXPECT_EQ(read("1,5,2\n1, 5, 2\n").samples.size(), 2u);
}

// Not only the first line: a later one written with decimal commas gets the same message, with
// its own line number, rather than "6 fields where the data lines have 3"; skipped with skip_bad.
TEST(SampleFile, ALaterLineWithDecimalCommasIsNamedWithItsLineNumber) {
  struct Case {
    const char* text;
    std::size_t line;
  };
  for (const Case& c : {Case{"1.5 2.5 3.5\n1,5 2,5 3,5\n4.5 5.5 6.5\n", 2},
                        Case{"# log\nmx my mz\n1 2 3\n4 5 6\n-1,5\t2 3,25\n7 8 9\n", 5}}) {
    SCOPED_TRACE(c.text);
    try {
      read(c.text);
      ADD_FAILURE() << "no error";
    } catch (const SampleFileError& error) {
      const std::string what = error.what();
      EXPECT_EQ(error.line(), c.line);
      EXPECT_EQ(what.rfind("line " + std::to_string(c.line) + ": ", 0), 0u) << what;
      EXPECT_NE(what.find("is written with decimal commas"), std::string::npos) << what;
      EXPECT_EQ(what.find("fields where the data lines have"), std::string::npos) << what;
    }
    const SampleFile skipped = read(c.text, {}, true);
    EXPECT_EQ(skipped.skipped_lines, 1u);
  }
  // A comma-separated file's wrong line keeps the field-count message: it is no decimal comma.
  try {
    read("1,2,3\n4,5,6,7\n");
    ADD_FAILURE() << "no error";
  } catch (const SampleFileError& error) {
    EXPECT_NE(std::string(error.what()).find("fields where the data lines have 3"),
              std::string::npos)
        << error.what();
  }
}

// A later line with decimal commas whose field count happens to be the file's ("1,5 2,5 3,5" is
// six fields, as "1 2 3 4 5 6") is named too, not read as the wrong numbers 1, 5, 2, whichever
// separators the file has and whichever columns are read.
TEST(SampleFile, ALaterLineWithDecimalCommasIsNamedWhenItHasTheFilesFieldCount) {
  struct Case {
    const char* text;
    std::size_t line;
  };
  for (const Case& c :
       {Case{"1 2 3 4 5 6\n1,5 2,5 3,5\n7 8 9 1 2 3\n", 2},
        Case{"1,2,3,4,5,6\n1,5 2,5 3,5\n7,8,9,1,2,3\n", 2},
        Case{"1, 2, 3, 4, 5, 6\n4, 5, 6, 7, 8, 9\n1,5 2,5 3,5\n7, 8, 9, 1, 2, 3\n", 3},
        Case{"0.5 1 2 3 4\n-1,5\t2 3,25\n7 8 9 1 2\n", 2}}) {
    // By --columns: nothing names the columns of these lines of more than three numbers.
    for (const std::vector<std::string>& columns :
         {std::vector<std::string>{"1", "2", "3"}, std::vector<std::string>{"4", "5", "3"}}) {
      SCOPED_TRACE(std::string(c.text) + " columns " + columns[0] + "," + columns[1] + "," +
                   columns[2]);
      try {
        read(c.text, columns);
        ADD_FAILURE() << "no error";
      } catch (const SampleFileError& error) {
        const std::string what = error.what();
        EXPECT_EQ(error.line(), c.line);
        EXPECT_NE(what.find("is written with decimal commas"), std::string::npos) << what;
      }
      const SampleFile skipped = read(c.text, columns, true);
      EXPECT_EQ(skipped.skipped_lines, 1u);
      EXPECT_EQ(skipped.samples.size(), c.line == 3 ? 3u : 2u);
    }
  }
}

TEST(SampleFile, ASemicolonSeparatedFileReadsItsCommasAsDecimalPoints) {
  const SampleFile file = read("mx;my;mz\n1,5;-2,25;3\n4.5; 5,5 ;6,5\n", {"mx", "my", "mz"});
  ASSERT_EQ(file.samples.size(), 2u);
  EXPECT_EQ(file.samples[0], Eigen::Vector3d(1.5, -2.25, 3));
  EXPECT_EQ(file.samples[1], Eigen::Vector3d(4.5, 5.5, 6.5));
  EXPECT_EQ(read("1,5;2,5;3,5\n").samples.at(0), Eigen::Vector3d(1.5, 2.5, 3.5));
  // A logger's metadata lines before the header, in the same spreadsheet's form.
  const SampleFile logged = read("Fs;50,00\nInitialization time;60\nmx;my;mz\n1,5;-2,25;3\n");
  ASSERT_EQ(logged.samples.size(), 1u);
  EXPECT_EQ(logged.samples[0], Eigen::Vector3d(1.5, -2.25, 3));
  EXPECT_EQ(logged.ignored_lines, 2u);
}

// The separator is decided on the header or the first data line: a ';' in a line read past
// before them (a title, a metadata pair) decides nothing.
TEST(SampleFile, TheHeaderOrTheFirstDataLineDecidesThatAFileIsSemicolonSeparated) {
  struct DecideCase {
    const char* legend;
    const char* text;
    std::vector<Eigen::Vector3d> samples;
    std::size_t ignored_lines;
    std::size_t header_names;  // 0: no header
  };
  const std::vector<DecideCase> cases = {
      {"a title with ';' before a comma CSV",
       "Logger v2; rate 50 Hz\nax,ay,az,mx,my,mz\n-0.5,0.25,1,1.5,2.5,3.5\n0,0,1,4,5,6\n",
       {{1.5, 2.5, 3.5}, {4, 5, 6}},
       1,
       6},
      {"a ';' metadata pair before comma data", "Fs;50,00\n1.5,2.5,3.5\n", {{1.5, 2.5, 3.5}}, 1, 0},
      {"';' metadata pairs before a ';' header",
       "Fs;50,00\nInitialization time;60\nmx;my;mz\n1,5;-2,25;3\n",
       {{1.5, -2.25, 3}},
       2,
       3},
      {"a ';' metadata pair before ';' data", "Fs;50,00\n1,5;2,5;3,5\n", {{1.5, 2.5, 3.5}}, 1, 0},
      {"a comma header, ';' data", "mx,my,mz\n1,5;2,5;3,5\n", {{1.5, 2.5, 3.5}}, 0, 3},
      // The header is the line of names the data follows: one before it is a title.
      {"a title with ';' and no numbers before a comma CSV",
       "Logger v2; no numbers here\nmx,my,mz\n-163,64,1\n-168,64,6\n",
       {{-163, 64, 1}, {-168, 64, 6}},
       1,
       3},
      {"a title with ';' and no numbers before comma data",
       "Logger v2; no numbers\n1,2,3\n",
       {{1, 2, 3}},
       1,
       0},
      {"a title with ';' and no numbers before a ';' CSV",
       "Logger v2; no numbers here\nmx;my;mz\n1,5;2,5;3,5\n",
       {{1.5, 2.5, 3.5}},
       1,
       3},
      {"two titles before a comma CSV",
       "Logger v2\nSensor; HMC\nmx,my,mz\n1,2,3\n",
       {{1, 2, 3}},
       2,
       3},
  };
  for (const DecideCase& row : cases) {
    SCOPED_TRACE(row.legend);
    const SampleFile file = read(row.text);
    EXPECT_EQ(file.samples, row.samples);
    EXPECT_EQ(file.ignored_lines, row.ignored_lines);
    EXPECT_EQ(file.header ? file.header->size() : 0U, row.header_names);
  }
}

// The columns named by --columns are looked for in the header, the line of names the data
// follows, not in a title before it; a name neither has is still an error naming the header.
TEST(SampleFile, ColumnNamesAreLookedForInTheHeaderNotInATitleBeforeIt) {
  const SampleFile file =
      read("Logger v2; no numbers here\nt,mx,my,mz\n9,1,2,3\n", {"mx", "my", "mz"});
  EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
  EXPECT_EQ(file.ignored_lines, 1u);
  ASSERT_TRUE(file.header);
  EXPECT_EQ(file.header->size(), 4u);
  for (const char* text : {"Logger v2; no numbers here\nt,mx,my\n9,1,2\n", "t,mx,my\n"}) {
    SCOPED_TRACE(text);
    try {
      read(text, {"mx", "my", "mz"});
      ADD_FAILURE() << "no error";
    } catch (const SampleFileError& error) {
      EXPECT_NE(std::string(error.what()).find("no column named 'mz'; the header (line "),
                std::string::npos)
          << error.what();
    }
  }
}

// A ';' file's fields are read with ',' as '.': an error quotes the line as the file writes it
// and names the line that made the file a ';' one.
TEST(SampleFile, AnErrorInASemicolonFileQuotesTheLineAsWrittenAndWhatMadeItSo) {
  struct SemicolonBad {
    const char* legend;
    const char* text;
    std::size_t line;
    std::vector<std::string> parts;  // all in the message
  };
  const std::vector<SemicolonBad> cases = {
      {"a field that is no number, header decided",
       "mx;my;mz\n1,5;2,5;3,5\n1,5;x,5;3\n",
       3,
       {"line 3: field 2 'x,5' is not a number", "as written '1,5;x,5;3'",
        "because line 1, its header, holds ';'"}},
      {"too few fields, the first data line decided",
       "Fs;50,00\n1,5;2,5;3,5\n1,5;2,5\n",
       3,
       {"line 3: too few fields (2)", "as written '1,5;2,5'",
        "because line 2, its first data line, holds ';'"}},
      {"the line that decides is the bad one",
       "Logger; 2; 50\n1;2;3\n",
       1,
       {"'Logger' is not a number", "as written 'Logger; 2; 50'",
        "because line 1, its first data line, holds ';'"}},
      {"another field count, past the fast path",
       "1,5;2,5;3,5\n1;2;3\n1;2;3;4,25\n",
       3,
       {"line 3: 4 fields where the data lines have 3", "as written '1;2;3;4,25'",
        "because line 1, its first data line"}},
  };
  for (const SemicolonBad& row : cases) {
    SCOPED_TRACE(row.legend);
    try {
      read(row.text);
      ADD_FAILURE() << "no error";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), row.line);
      for (const std::string& part : row.parts)
        EXPECT_NE(std::string(error.what()).find(part), std::string::npos)
            << part << " not in: " << error.what();
    }
  }
  // A comma file's message says nothing of ';'.
  try {
    read("Fs;50,00\n1.5,2.5,3.5\n1.5,x,3\n");
    ADD_FAILURE() << "no error";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(std::string(error.what()).find("';'"), std::string::npos) << error.what();
  }
}

// A line quoted in a message: a NUL would end the message where it is printed, an ESC would
// reach the terminal.
TEST(SampleFile, MessagesQuoteControlBytesEscaped) {
  std::string text = "1 2 3\n1 a";
  text += '\0';
  text += "b\x1b[2J 3\n";
  try {
    read(text);
    FAIL() << "no error";
  } catch (const SampleFileError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("'a\\x00b\\x1b[2J'"), std::string::npos) << message;
    EXPECT_EQ(message.find('\0'), std::string::npos);
    EXPECT_EQ(message.find('\x1b'), std::string::npos);
  }
}

TEST(SampleFile, UnknownColumnNameListsTheHeadersNames) {
  try {
    read("ax,ay,az,mx,my,mz\n0,0,1,1,2,3\n", {"mx", "my", "bz"}, true);
    FAIL() << "no error";
  } catch (const SampleFileError& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("no column named 'bz'"), std::string::npos) << message;
    EXPECT_NE(message.find("'ax', 'ay', 'az', 'mx', 'my', 'mz'"), std::string::npos) << message;
    EXPECT_EQ(error.line(), 1u);
  }
}

TEST(SampleFile, ColumnNamesNeedAHeader) {
  EXPECT_THROW(read("1,2,3\n", {"mx", "my", "mz"}), SampleFileError);
  EXPECT_THROW(read("# only a comment\n", {"mx", "my", "mz"}), SampleFileError);
}

TEST(SampleFile, RejectsABadColumnSpec) {
  EXPECT_THROW(read("1 2 3\n", {"0", "1", "2"}), SampleFileError);
  EXPECT_THROW(read("1 2 3\n", {"1", "2"}), SampleFileError);
}

TEST(SampleFile, EmptyInputGivesNoSamples) {
  EXPECT_TRUE(read("").samples.empty());
  EXPECT_TRUE(read("# nothing\n\n").samples.empty());
  const SampleFile header_only = read("x,y,z\n");
  EXPECT_TRUE(header_only.samples.empty());
  EXPECT_TRUE(header_only.header.has_value());
}

TEST(ColumnList, SplitsThreeEntries) {
  EXPECT_EQ(parse_column_list("mx,my,mz"), (std::vector<std::string>{"mx", "my", "mz"}));
  EXPECT_EQ(parse_column_list("4, 5, 6"), (std::vector<std::string>{"4", "5", "6"}));
  EXPECT_THROW(parse_column_list("1,2"), std::invalid_argument);
  EXPECT_THROW(parse_column_list("1,,3"), std::invalid_argument);
  EXPECT_THROW(parse_column_list("1,2,3,4"), std::invalid_argument);
  // One column twice as written: the message names it.
  for (const char* text : {"1,1,2", "01,2,1", "mx,my,mx"}) {
    SCOPED_TRACE(text);
    try {
      parse_column_list(text);
      ADD_FAILURE() << "parsed";
    } catch (const std::invalid_argument& error) {
      EXPECT_NE(std::string(error.what()).find("twice"), std::string::npos) << error.what();
      EXPECT_NE(std::string(error.what()).find(text[0] == 'm' ? "'mx'" : "column '1'"),
                std::string::npos)
          << error.what();
    }
  }
  // Alike only without case: two columns when the header has both, the reader decides.
  EXPECT_EQ(parse_column_list("mx,MX,my").size(), 3U);
}

}  // namespace
}  // namespace magcal::input

namespace magcal::input {
namespace {

// Files as people have them: loggers' metadata before the header, other sensors' columns,
// serial-monitor copies, JSON lines.
TEST(SampleFile, SkipsLoggerMetadataBeforeTheHeaderAndCountsIt) {
  // The head of a QMC5883L capture as its logger writes it: metadata lines, then the header.
  const std::string text = "Fs,50.00\nInitialization time,60\nmx,my,mz\n1,2,3\n4,5,6\n";
  const SampleFile plain = read(text);
  ASSERT_EQ(plain.samples.size(), 2U);
  EXPECT_EQ(plain.samples[1], Eigen::Vector3d(4, 5, 6));
  EXPECT_EQ(plain.ignored_lines, 2U);
  ASSERT_TRUE(plain.header);
  EXPECT_EQ(plain.header->front(), "mx");
  const SampleFile by_name = read(text, {"mz", "my", "mx"});
  ASSERT_EQ(by_name.samples.size(), 2U);
  EXPECT_EQ(by_name.samples[0], Eigen::Vector3d(3, 2, 1));
}

// One rule for the lines before the data: a line of more words than numbers (a title, a note,
// with three numbers or more as well as with one) is metadata, read past and counted, whether
// the header follows it or the data; the header is the line of names the data follows. A bad
// data line of as many numbers as words stays an error.
TEST(SampleFile, LinesOfMoreWordsThanNumbersBeforeTheDataAreMetadata) {
  const std::string body = "mx,my,mz\n1,2,3\n4,5,6\n";
  for (const std::string title :
       {"Magnetometer log, 100 Hz, 3 axes, 16 bit\n", "Logged 2024-05-01 by rig 3 unit 12 run 4\n",
        "Calibration run 7\n", "HMC5883L rev 2\n", "Logger v2.1 started\n",
        "My log 2024-01-01\nrate: 50 Hz\nsensor,HMC5883L\nFs,50\n"}) {
    SCOPED_TRACE(title);
    for (const bool skip_bad : {false, true}) {
      const SampleFile file = read(title + body, {}, skip_bad);
      EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}, {4, 5, 6}}));
      EXPECT_EQ(file.header, (std::vector<std::string>{"mx", "my", "mz"}));
      EXPECT_EQ(file.skipped_lines, 0U);
      EXPECT_EQ(read(title + body, {"mz", "my", "mx"}).samples.front(), Eigen::Vector3d(3, 2, 1));
    }
  }
  EXPECT_EQ(read("Calibration run 7\n" + body).ignored_lines, 1U);
  // Between the header and the data, and before data without a header, the same.
  EXPECT_EQ(read("mx,my,mz\nrun 7 at 50 Hz\n1,2,3\n").samples.size(), 1U);
  EXPECT_EQ(read("Calibration run 7\n1 2 3\n").samples.size(), 1U);
  EXPECT_EQ(read("Logger v2; rate 50 Hz; 3 axes\n1,5;2,5;3,5\n").samples,
            (std::vector<Eigen::Vector3d>{{1.5, 2.5, 3.5}}));
  // After the first sample such a line is a bad line, as before.
  EXPECT_THROW(read(body + "Calibration run 7\n"), SampleFileError);
  // As many numbers as words, or a pair whose key is a number: a data line, bad here.
  for (const std::string bad : {"rig 3 unit 12 run 4\n", "2.5,-3\n"}) {
    SCOPED_TRACE(bad);
    EXPECT_THROW(read(bad + "1 2 3\n"), SampleFileError);
  }
}

// Nothing names the columns of a line of more than three numbers (no header, no --columns):
// its first three are as likely a time or an accelerometer as the field, so the file is
// refused, even with skip_bad, saying what the line holds and the --columns that reads it.
TEST(SampleFile, MoreThanThreeNumbersWithNothingNamingThemAreRefused) {
  struct Refused {
    const char* legend;
    const char* text;
    std::size_t line;
    std::vector<std::string> parts;
  };
  const std::vector<Refused> cases = {
      {"an accelerometer before the field",
       "-0.0969686,0.148642,-1.02146,-0.13622,0.2737,-0.17024\n",
       1,
       {"line 1: 6 numbers, where a line holds 3 (x, y, z)", "4 '-0.13622'", "--columns 4,5,6"}},
      {"a millis column",
       "0,28.63,-26.86,45.13\n20,29.1,-7.8,-34.0\n",
       1,
       {"line 1: 4 numbers", "1 '0', 2 '28.63'", "--columns 2,3,4"}},
      {"after a title",
       "Calibration run 7\n1714560000.000 28.8 -49.6 -26.8\n",
       2,
       {"line 2: 4 numbers", "--columns 2,3,4"}},
      {"a ';' file, its numbers as written",
       "0;28,63;-26,86;45,13\n",
       1,
       {"2 '28,63'", "--columns 2,3,4"}},
  };
  for (const Refused& c : cases) {
    SCOPED_TRACE(c.legend);
    for (const bool skip_bad : {false, true}) {
      try {
        read(c.text, {}, skip_bad);
        ADD_FAILURE() << "read";
      } catch (const SampleFileError& error) {
        EXPECT_EQ(error.line(), c.line);
        for (const std::string& part : c.parts)
          EXPECT_NE(std::string(error.what()).find(part), std::string::npos)
              << part << " not in: " << error.what();
      }
    }
  }
  // Named, they are read: by --columns, or by a header.
  EXPECT_EQ(read("0,28.63,-26.86,45.13\n", {"2", "3", "4"}).samples.front(),
            Eigen::Vector3d(28.63, -26.86, 45.13));
  EXPECT_EQ(read("t,mx,my,mz\n0,28.63,-26.86,45.13\n").samples.front(),
            Eigen::Vector3d(28.63, -26.86, 45.13));
  // Three numbers among other fields need no names.
  EXPECT_EQ(read("2024-05-01T12:00:00Z,1,2,3\n").samples.front(), Eigen::Vector3d(1, 2, 3));
}

// --columns names a header's column as the header's own names are compared: without case and
// '_', '.', '-', ' '; the name as written first, and a name alike to two columns is ambiguous.
TEST(SampleFile, ColumnNamesMatchTheHeaderAsItsNamesAreCompared) {
  const std::string text = "Time,AccX,AccY,AccZ,MagX,MagY,MagZ\n0,1,2,3,4,5,6\n";
  for (const std::vector<std::string>& columns :
       {std::vector<std::string>{"magx", "magy", "magz"},
        std::vector<std::string>{"MAG_X", "mag y", "mag.z"},
        std::vector<std::string>{"MagX", "MagY", "MagZ"}}) {
    SCOPED_TRACE(columns[0]);
    EXPECT_EQ(read(text, columns).samples.front(), Eigen::Vector3d(4, 5, 6));
  }
  EXPECT_EQ(read("mag_x,MagX,my,mz\n1,2,3,4\n", {"MagX", "my", "mz"}).samples.front(),
            Eigen::Vector3d(2, 3, 4));
  try {
    read("mag_x,MagX,my,mz\n1,2,3,4\n", {"magx", "my", "mz"});
    ADD_FAILURE() << "read";
  } catch (const SampleFileError& error) {
    EXPECT_NE(std::string(error.what()).find("'magx' names 2 columns"), std::string::npos)
        << error.what();
    EXPECT_NE(std::string(error.what()).find("'mag_x', 'MagX'"), std::string::npos) << error.what();
  }
}

// x, y and z are three columns: one given twice, by number, by name, or by both, is refused.
TEST(SampleFile, AColumnGivenTwiceIsRefusedNamingIt) {
  const std::string text = "mx,my,mz\n1,2,3\n";
  const struct {
    std::vector<std::string> columns;
    const char* part;
  } cases[] = {
      {{"1", "1", "2"}, "--columns '1' and '1' are both column 1"},
      {{"mx", "my", "1"}, "--columns 'mx' and '1' are both column 1 ('mx' in the header, line 1)"},
      {{"mx", "my", "MX"}, "--columns 'mx' and 'MX' are both column 1"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.part);
    try {
      read(text, c.columns, true);
      ADD_FAILURE() << "read";
    } catch (const SampleFileError& error) {
      EXPECT_NE(std::string(error.what()).find(c.part), std::string::npos) << error.what();
    }
  }
}

TEST(SampleFile, PicksTheMagnetometerColumnsByTheirNames) {
  const std::vector<ReadCase> cases = {
      {"ax..mz", "ax,ay,az,gx,gy,gz,mx,my,mz\n1,2,3,4,5,6,7,8,9\n", {}, {{7, 8, 9}}},
      {"mag_x", "time,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z\n0,1,2,3,4,5,6\n", {}, {{4, 5, 6}}},
      {"magX", "t magX magY magZ\n0 4 5 6\n", {}, {{4, 5, 6}}},
      {"Mx", "Ax,Ay,Az,Mx,My,Mz\n1,2,3,4,5,6\n", {}, {{4, 5, 6}}},
      {"order in the header does not matter", "mz,my,mx\n3,2,1\n", {}, {{1, 2, 3}}},
      {"compass_x with a suffix",
       "compass_x_raw,compass_y_raw,compass_z_raw\n1,2,3\n",
       {},
       {{1, 2, 3}}},
      {"bare axis letters pass over a time column", "t,x,y,z\n0,1,2,3\n", {}, {{1, 2, 3}}},
      {"phyphox's field columns past its time column",
       "\"Time (s)\",\"Magnetic Field x (\xc2\xb5T)\",\"Magnetic Field y (\xc2\xb5T)\","
       "\"Magnetic Field z (\xc2\xb5T)\"\n0.01,4,5,6\n",
       {},
       {{4, 5, 6}}},
      {"Bx, By, Bz past a timestamp", "timestamp,Bx,By,Bz\n1700000000,4,5,6\n", {}, {{4, 5, 6}}},
      {"B_x (uT)", "t,B_x (uT),B_y (uT),B_z (uT)\n0,4,5,6\n", {}, {{4, 5, 6}}},
      {"no header: the line's three numbers", "2024-05-01T12:00:00Z,1,2,3\n", {}, {{1, 2, 3}}},
  };
  for (const ReadCase& c : cases) {
    const SampleFile file = read(c.text, c.columns);
    EXPECT_EQ(file.samples, c.expected) << c.legend;
    EXPECT_TRUE(file.warnings.empty()) << c.legend;
  }
}

// A header not naming a magnetometer's x, y and z still gives the first three numbers (past a time
// column), but says which three were fitted and that --columns picks the magnetometer's.
TEST(SampleFile, WarnsWhenTheHeaderDoesNotNameTheMagnetometersAxes) {
  constexpr const char* kAdvice = "; choose the magnetometer's with --columns (by number or name)";
  const struct {
    const char* legend;
    const char* text;
    Eigen::Vector3d expected;
    const char* warning;  // before kAdvice
  } cases[] = {
      {"the first three numbers",
       "a,b,c,d\n0,1,2,3\n",
       {0, 1, 2},
       "the header (line 1) does not name a magnetometer's x, y and z ('a', 'b', 'c', 'd'): the "
       "fitted columns "
       "are 'a', 'b', 'c', the first three numbers"},
      {"another sensor's units",
       "time,temp,pressure,hum\n0,21.5,1013,40\n",
       {21.5, 1013, 40},
       "the header (line 1) does not name a magnetometer's x, y and z ('time', 'temp', 'pressure', "
       "'hum'): the "
       "fitted columns are 'temp', 'pressure', 'hum', the first three numbers past the time "
       "column 'time'"},
      {"after a title",
       "Logger v2\nu,v,w\n1,2,3\n",
       {1, 2, 3},
       "the header (line 2) does not name a magnetometer's x, y and z ('u', 'v', 'w'): the fitted "
       "columns are "
       "'u', 'v', 'w', the first three numbers"},
      // Numbers, but of the time: never an axis by default.
      {"past a time column t", "t,a,b,c\n0,1,2,3\n", {1, 2, 3}, "the time column 't'"},
      {"past \"Time (s)\"", "Time (s),a,b,c\n0,1,2,3\n", {1, 2, 3}, "column 'Time (s)'"},
      {"past timestamp", "timestamp;a;b;c\n0;1;2;3\n", {1, 2, 3}, "column 'timestamp'"},
      {"past millis", "millis a b c\n0 1 2 3\n", {1, 2, 3}, "column 'millis'"},
      {"past time_ms", "time_ms,a,b,c\n0,1,2,3\n", {1, 2, 3}, "column 'time_ms'"},
      {"past TimeUS", "TimeUS,a,b,c\n0,1,2,3\n", {1, 2, 3}, "column 'TimeUS'"},
      {"past a time column between",
       "a,t [s],b,c\n0,1,2,3\n",
       {0, 2, 3},
       "are 'a', 'b', 'c', the first three numbers past the time column 't [s]'"},
      {"temp is no time",
       "temp,a,b,c\n0,1,2,3\n",
       {0, 1, 2},
       "are 'temp', 'a', 'b', the first three numbers"},
      {"only two axes named",
       "mx,my,temp\n1,2,3\n",
       {1, 2, 3},
       "are 'mx', 'my', 'temp', the first three numbers"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.legend);
    const SampleFile file = read(c.text);
    EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{c.expected}));
    ASSERT_EQ(file.warnings.size(), 1U);
    EXPECT_NE(file.warnings[0].find(std::string(c.warning) + kAdvice), std::string::npos)
        << file.warnings[0];
  }
  // Said once: the other sensor's warning already advises --columns.
  const SampleFile accelerometer = read("ax,ay,az,temp\n1,2,3,20\n");
  ASSERT_EQ(accelerometer.warnings.size(), 1U);
  EXPECT_EQ(accelerometer.warnings[0].find("does not name a magnetometer's"), std::string::npos);
  // Nothing to say when --columns chose them, nor without a header, nor for axis names.
  EXPECT_TRUE(read("a,b,c,d\n0,1,2,3\n", {"2", "3", "4"}).warnings.empty());
  EXPECT_TRUE(read("a,b,c,d\n0,1,2,3\n", {"b", "c", "d"}).warnings.empty());
  EXPECT_TRUE(read("0,1,2\n").warnings.empty());
  EXPECT_TRUE(read("t,x,y,z\n0,1,2,3\n").warnings.empty());
  EXPECT_TRUE(read("x_counts y_counts z_counts intact\n1 2 3 1\n").warnings.empty());
}

TEST(SampleFile, SplitsAHeaderOnItsSeparatorOnlySoNamesMayHoldBlanks) {
  const std::vector<ReadCase> cases = {
      {"commas", "Acc X,Acc Y,Acc Z,Mag X,Mag Y,Mag Z\n1,2,3,4,5,6\n", {}, {{4, 5, 6}}},
      {"semicolons", "Acc X;Acc Y;Acc Z;Mag X;Mag Y;Mag Z\n1;2;3;4,5;5;6\n", {}, {{4.5, 5, 6}}},
      {"tabs", "Acc X\tAcc Y\tAcc Z\tMag X\tMag Y\tMag Z\n1\t2\t3\t4\t5\t6\n", {}, {{4, 5, 6}}},
      {"a blank in a time column's name",
       "time stamp,ax,ay,az,mx,my,mz\n0,1,2,3,4,5,6\n",
       {},
       {{4, 5, 6}}},
      {"blanks around comma-separated names",
       "ax, ay, az, mx, my, mz\n1, 2, 3, 4, 5, 6\n",
       {},
       {{4, 5, 6}}},
      {"quoted names", "\"t\",\"Mag X\",\"Mag Y\",\"Mag Z\"\n0,4,5,6\n", {}, {{4, 5, 6}}},
  };
  for (const ReadCase& c : cases) {
    const SampleFile file = read(c.text, c.columns);
    EXPECT_EQ(file.samples, c.expected) << c.legend;
    EXPECT_TRUE(file.warnings.empty()) << c.legend;
  }
  EXPECT_EQ(read("Acc X,Acc Y,Acc Z,Mag X,Mag Y,Mag Z\n1,2,3,4,5,6\n").header,
            (std::vector<std::string>{"Acc X", "Acc Y", "Acc Z", "Mag X", "Mag Y", "Mag Z"}));
  // Named like mag_x, in any case, with or without the blank.
  for (const char* name : {"Mag X", "mag x", "MAG  X", "Mag X (uT)", "mag_x [uT]", "mx (G)"})
    EXPECT_TRUE(is_magnetometer_name(name, 0)) << name;
}

TEST(SampleFile, AHeaderWithMoreOrFewerNamesThanTheDataLineHasFieldsIsNamed) {
  // Its names chose the columns: they cannot be matched to the fields.
  try {
    read("t,mx,my,mz\n1,2,3\n");
    FAIL() << "no error";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 2U);
    EXPECT_NE(std::string(error.what()).find("has 4 names but line 2, the first data line, has 3"),
              std::string::npos)
        << error.what();
  }
  // The header only names: a warning, and the first three numbers (which it names no axes of).
  const SampleFile named_only = read("a,b\n1,2,3\n");
  EXPECT_EQ(named_only.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
  ASSERT_EQ(named_only.warnings.size(), 2U);
  EXPECT_NE(named_only.warnings[0].find("'a', 'b', field 3"), std::string::npos)
      << named_only.warnings[0];
  EXPECT_NE(named_only.warnings[1].find("2 names"), std::string::npos) << named_only.warnings[1];
  // A trailing comma on either side is no mismatch.
  EXPECT_TRUE(read("mx,my,mz\n1,2,3,\n").warnings.empty());
  EXPECT_TRUE(read("mx,my,mz,\n1,2,3\n").warnings.empty());
}

// A torn first data line after a header is a bad line like any other: skipped with skip_bad,
// the header then compared with the next line; without, the header's error. A header no data
// line matches stays an error.
TEST(SampleFile, WithSkipBadATornFirstDataLineAfterAHeaderIsSkipped) {
  const std::string good = "1,2,3\n4,5,6\n7,8,9\n";
  for (const char* torn : {"2.5,-3\n", "2.5,-3,4,1\n", "1,2\n3,4\n"}) {
    SCOPED_TRACE(torn);
    const SampleFile skipped = read("mx,my,mz\n" + std::string(torn) + good, {}, true);
    EXPECT_EQ(skipped.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}, {4, 5, 6}, {7, 8, 9}}));
    EXPECT_EQ(skipped.skipped_lines, std::string(torn) == "1,2\n3,4\n" ? 2U : 1U);
    EXPECT_TRUE(skipped.warnings.empty()) << skipped.warnings[0];
    // The same line later is skipped as well: the first line is no different.
    EXPECT_EQ(
        read("mx,my,mz\n1,2,3\n" + std::string(torn) + "4,5,6\n7,8,9\n", {}, true).skipped_lines,
        skipped.skipped_lines);
    try {
      read("mx,my,mz\n" + std::string(torn) + good);
      ADD_FAILURE() << "the torn line was read";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), 2U);
      EXPECT_NE(std::string(error.what())
                    .find("the header (line 1) has 3 names but line 2, the "
                          "first data line, has"),
                std::string::npos)
          << error.what();
    }
  }
  // Columns named by --columns: the same.
  EXPECT_EQ(read("t,mx,my,mz\n0,2.5\n0,1,2,3\n", {"mx", "my", "mz"}, true).samples,
            (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
  // A header that no data line matches: an error with skip_bad too, naming the first line.
  try {
    read("t,mx,my,mz\n1,2,3\n4,5,6\n", {}, true);
    ADD_FAILURE() << "a header of 4 names was matched to lines of 3 fields";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 2U);
    EXPECT_STREQ(error.what(),
                 "the header (line 1) has 4 names but line 2, the first data line, has 3 "
                 "fields: its names cannot be matched to the fields; choose the columns by "
                 "number with --columns (nor has any later line as many fields)");
  }
  // A header that only names: the warning is of the first line read, not of one skipped (no
  // width mismatch), and only that it names no axes.
  const SampleFile named_only = read("a,b,c\n2.5,-3\n1,2,3\n", {}, true);
  EXPECT_EQ(named_only.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
  ASSERT_EQ(named_only.warnings.size(), 1U);
  EXPECT_NE(named_only.warnings[0].find("does not name a magnetometer's"), std::string::npos)
      << named_only.warnings[0];
}

TEST(SampleFile, AUnitInParenthesesOrBracketsReadsAsTheUnitSuffix) {
  struct UnitCase {
    const char* text;
    Eigen::Vector3d expected;
    Unit unit;
  };
  const std::vector<UnitCase> cases = {
      {"MagX (uT),MagY (uT),MagZ (uT)\n1,2,3\n", {1, 2, 3}, Unit::microtesla},
      {"mag_x [uT],mag_y [uT],mag_z [uT]\n1,2,3\n", {1, 2, 3}, Unit::microtesla},
      {"ax (g),ay (g),az (g),mx (G),my (G),mz (G)\n1,2,3,4,5,6\n", {4, 5, 6}, Unit::gauss},
      {"t,mx (mG),my (mG),mz (mG)\n0,4,5,6\n", {4, 5, 6}, Unit::milligauss},
      {"t,x (uT),y (uT),z (uT)\n0,4,5,6\n", {4, 5, 6}, Unit::microtesla},
      {"time stamp,mx,my,mz\n0,4,5,6\n", {4, 5, 6}, Unit::unknown},
      {"Time (s),Magnetic Field x (\xc2\xb5T),Magnetic Field y (\xc2\xb5T),"
       "Magnetic Field z (\xc2\xb5T)\n0,4,5,6\n",
       {4, 5, 6},
       Unit::microtesla},
      {"Time (s),Bx (mG),By (mG),Bz (mG)\n0,4,5,6\n", {4, 5, 6}, Unit::milligauss},
  };
  for (const UnitCase& c : cases) {
    const SampleFile file = read(c.text);
    EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{c.expected})) << c.text;
    EXPECT_EQ(file.unit, c.unit) << c.text;
  }
  EXPECT_THROW(read("mx (mG),my (mG),mz (uT)\n1,2,3\n"), SampleFileError);
}

TEST(SampleFile, ReadsQuotedFieldsOfSpreadsheetExports) {
  const SampleFile file = read(
      "\"ax\",\"ay\",\"az\",\"mx\",\"my\",\"mz\"\n\"-0.5\",\"1\",\"2\",\"-3.25\",\"4\",\"5\"\n"
      "\"1\",\"2\",\"3\",\"4\",\"5\",\"6\"\n");
  EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{{-3.25, 4, 5}, {4, 5, 6}}));
  EXPECT_EQ(file.header, (std::vector<std::string>{"ax", "ay", "az", "mx", "my", "mz"}));
  EXPECT_EQ(read("\"1\" \"2\" \"3\"\n").samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
}

TEST(SampleFile, RecognisesMagnetometerNamesAndNotOthers) {
  for (const char* name : {"mx", "MX", "mag_x", "magX", "Mag.X", "magnetometer_x", "compass-x",
                           "hx", "x_mag", "mx_raw", "magx_uT", "Bx", "B_x", "bx_uT",
                           "Magnetic Field x", "Magnetic field x (\xc2\xb5T)"}) {
    EXPECT_TRUE(is_magnetometer_name(name, 0)) << name;
  }
  for (const char* name :
       {"x", "ax", "gx", "acc_x", "gyro_x", "max", "my", "time", "mxy", "bxy", "by", "Magnetic"}) {
    EXPECT_FALSE(is_magnetometer_name(name, 0)) << name;
  }
  EXPECT_TRUE(is_magnetometer_name("mag_z", 2));
}

TEST(SampleFile, WarnsWhenTheFittedColumnsAreNamedLikeAnotherSensors) {
  constexpr const char* kAdvice = "choose them with --columns";
  const SampleFile by_default = read("ax,ay,az,temp\n1,2,3,20\n");
  ASSERT_EQ(by_default.warnings.size(), 1U);
  EXPECT_NE(by_default.warnings[0].find("'ax'"), std::string::npos) << by_default.warnings[0];
  EXPECT_NE(by_default.warnings[0].find(kAdvice), std::string::npos) << by_default.warnings[0];
  // --columns chose them: the warning says what they are named like, not to do what was done.
  const SampleFile by_index = read("t,gyro_x,gyro_y,gyro_z\n0,1,2,3\n", {"2", "3", "4"});
  ASSERT_EQ(by_index.warnings.size(), 1U);
  EXPECT_NE(by_index.warnings[0].find("gyro_x"), std::string::npos);
  EXPECT_EQ(by_index.warnings[0].find(kAdvice), std::string::npos) << by_index.warnings[0];
  const SampleFile by_name = read("ax,ay,az,mx,my,mz\n1,2,3,4,5,6\n", {"ax", "ay", "az"});
  ASSERT_EQ(by_name.warnings.size(), 1U);
  EXPECT_NE(by_name.warnings[0].find("'ax'"), std::string::npos);
  EXPECT_EQ(by_name.warnings[0].find(kAdvice), std::string::npos) << by_name.warnings[0];
  EXPECT_TRUE(read("mx,my,mz\n1,2,3\n").warnings.empty());
}

TEST(SampleFile, ReadsArduinoSerialMonitorCopiesAndMotionCalRawLines) {
  const std::vector<ReadCase> cases = {
      {"timestamps", "12:01:02.345 -> 1,2,3\n12:01:02.365 -> 4,5,6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"timestamped header", "12:01:02.300 -> mx,my,mz\n12:01:02.345 -> 1,2,3\n", {}, {{1, 2, 3}}},
      {"MotionCal Raw: the magnetometer is fields 7-9",
       "Raw:10,20,8192,0,-1,2,-51,203,-412\nUni:0.01,0.02,9.8,0,0,0,-5.1,20.3,-41.2\n"
       "Raw:11,21,8190,1,0,2,-52,204,-410\n",
       {},
       {{-5.1, 20.3, -41.2}, {-5.2, 20.4, -41.0}}},  // in uT, as the Uni: line has them
      {"MotionCal Raw with timestamps",
       "09:00:00.000 -> Raw:1,2,3,4,5,6,7,8,9\n09:00:00.020 -> Cal1:0,0,0,0,0,0,0,0,0,0\n",
       {},
       {{0.7, 0.8, 0.9}}},
      {"MotionCal Raw, columns chosen: the fields as they are",
       "Raw:1,2,3,4,5,6,7,8,9\n",
       {"7", "8", "9"},
       {{7, 8, 9}}},
  };
  for (const ReadCase& c : cases) {
    EXPECT_EQ(read(c.text, c.columns).samples, c.expected) << c.legend;
  }
  EXPECT_EQ(read(cases[2].text).ignored_lines, 1U);
  EXPECT_EQ(read(cases[2].text).microtesla_samples, 2U);
  EXPECT_EQ(read(cases[0].text).microtesla_samples, 0U);
  EXPECT_EQ(read(cases[4].text, cases[4].columns).microtesla_samples, 0U);
}

// The comment line magcald's GET /samples writes before its header names the chip, and says
// who named it when the device did not: magcald's --chip ("(configured)") or nobody, its default
// ("(default)"); other comments name none.
TEST(SampleFile, AChipCommentBeforeTheHeaderNamesTheSamplesChipAndWhoNamedIt) {
  const SampleFile named =
      read(chip_comment_line("qmc5883l", ChipSource::device) + "x_uT,y_uT,z_uT\n1,2,3\n");
  EXPECT_EQ(chip_comment_line("qmc5883l", ChipSource::device), "# chip: qmc5883l\n");
  EXPECT_EQ(named.chip, "qmc5883l");
  EXPECT_EQ(named.chip_source, ChipSource::device);
  EXPECT_EQ(named.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
  const struct {
    ChipSource source;
    const char* line;
  } cases[] = {{ChipSource::configured, "# chip: hmc5883l (configured)\n"},
               {ChipSource::unrecorded, "# chip: hmc5883l (unrecorded)\n"},
               {ChipSource::fallback, "# chip: hmc5883l (default)\n"}};
  for (const auto& c : cases) {
    EXPECT_EQ(chip_comment_line("hmc5883l", c.source), c.line);
    const SampleFile file = read(std::string(c.line) + "x_uT,y_uT,z_uT\n1,2,3\n");
    EXPECT_EQ(file.chip, "hmc5883l") << c.line;
    EXPECT_EQ(file.chip_source, c.source) << c.line;
  }
  // Not a source: the text stays the chip's name, which `magcal fit` warns is no driver's.
  EXPECT_EQ(read("# chip: hmc5883l (spare)\nx_uT,y_uT,z_uT\n1,2,3\n").chip, "hmc5883l (spare)");
  EXPECT_EQ(read("# logged on bench 2\nx,y,z\n1,2,3\n").chip, "");
}

// What magcald's GET /samples sends: a chip line, the header naming the unit, `rows` samples.
std::string samples_download(std::string_view chip, ChipSource source, Unit unit, int rows,
                             int first = 0) {
  std::string text = chip_comment_line(chip, source) + axis_columns_header(unit) + "\n";
  for (int i = first; i < first + rows; ++i)
    text += std::to_string(i) + "," + std::to_string(-i) + ",0.5\n";
  return text;
}

// Two GET /samples downloads joined into one file (each its chip line and header): the same
// chip twice reads as one file, two chips are an error naming both lines (one fit is of one
// sensor, one export of one frame), and a chip named only after samples is taken with a
// warning that says so.
TEST(SampleFile, AChipLineAfterTheDataIsHonouredAndTwoChipsAreAnError) {
  const std::string qmc =
      chip_comment_line("qmc5883l", ChipSource::device) + "x_uT,y_uT,z_uT\n1,2,3\n";
  const std::string hmc =
      chip_comment_line("hmc5883l", ChipSource::device) + "x_uT,y_uT,z_uT\n4,5,6\n";
  const SampleFile same =
      read(samples_download("qmc5883l", ChipSource::device, Unit::microtesla, 300) +
           samples_download("qmc5883l", ChipSource::fallback, Unit::microtesla, 300, 300) +
           samples_download("qmc5883l", ChipSource::configured, Unit::microtesla, 300, 600));
  EXPECT_EQ(same.chip, "qmc5883l");
  EXPECT_EQ(same.chip_source, ChipSource::fallback) << "the least trusted line's source";
  EXPECT_EQ(same.sample_count, 900u);
  EXPECT_EQ(same.samples.back(), Eigen::Vector3d(899, -899, 0.5));
  EXPECT_EQ(same.ignored_lines, 2u) << "the second and third headers";
  EXPECT_EQ(same.unit, Unit::microtesla);
  EXPECT_TRUE(same.warnings.empty()) << same.warnings[0];
  try {
    read(qmc + hmc);
    ADD_FAILURE() << "two chips in one file were read";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 4u);
    EXPECT_STREQ(error.what(),
                 "line 4 names the chip 'hmc5883l', line 1 'qmc5883l': one file's samples are "
                 "of one chip (files of two sensors joined?)");
  }
  const SampleFile late = read("1,2,3\n# chip: qmc5883l\n4,5,6\n");
  EXPECT_EQ(late.chip, "qmc5883l");
  EXPECT_EQ(late.warnings,
            (std::vector<std::string>{"line 2 names the chip 'qmc5883l' after data "
                                      "lines (from line 1), taken as that chip's too"}));
}

// A header line again after data lines is read past as files joined; one naming the fitted
// columns in another unit is an error naming both lines, even with skip_bad; other lines of
// names are malformed as before.
TEST(SampleFile, AHeaderRepeatedAfterTheDataIsReadPastUnlessItNamesAnotherUnit) {
  const SampleFile joined = read("x,y,z\n1,2,3\nx,y,z\n4,5,6\n");
  EXPECT_EQ(joined.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}, {4, 5, 6}}));
  EXPECT_EQ(joined.ignored_lines, 1u);
  EXPECT_EQ(joined.skipped_lines, 0u);
  EXPECT_EQ(read("t;mx;my;mz\n0;1,5;2;3\nt;mx;my;mz\n1;4;5;6,5\n").samples,
            (std::vector<Eigen::Vector3d>{{1.5, 2, 3}, {4, 5, 6.5}}));
  for (const bool skip_bad : {false, true}) {
    try {
      read(samples_download("qmc5883l", ChipSource::device, Unit::microtesla, 300) +
               samples_download("qmc5883l", ChipSource::device, Unit::milligauss, 300),
           {}, skip_bad);
      ADD_FAILURE() << "read samples in uT and mG as one unit";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), 304u);
      EXPECT_STREQ(error.what(),
                   "line 304 names the fitted columns x_mG, y_mG, z_mG, in mG, the header (line 2) "
                   "x_uT, y_uT, z_uT: one fit needs one unit (files in two units joined?)");
    }
  }
  try {
    read("x_uT,y_uT,z_uT\n1,2,3\nmx,my,mz\n4,5,6\n");
    ADD_FAILURE() << "another header was read past";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 3u);
    EXPECT_NE(std::string(error.what()).find("'mx' is not a number"), std::string::npos)
        << error.what();
  }
}

// The header magcald's GET /samples writes (x_uT,y_uT,z_uT, ...; axis_column_name) names the
// samples' unit, as Raw: lines do; other headers name none.
TEST(SampleFile, AHeaderNamingTheColumnsByUnitSetsTheSamplesUnit) {
  for (const UnitInfo& info : kUnits) {
    if (info.unit == Unit::unknown) continue;
    const std::string x = axis_column_name(0, info.unit);
    const std::string y = axis_column_name(1, info.unit);
    const std::string z = axis_column_name(2, info.unit);
    const SampleFile plain = read(x + "," + y + "," + z + "\n1,2,3\n4,5,6\n");
    EXPECT_EQ(plain.unit, info.unit) << x;
    EXPECT_EQ(plain.unit_source, "its header names the columns " + x + ", " + y + ", " + z);
    EXPECT_EQ(plain.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}, {4, 5, 6}}));
    // Without magnetometer names, the unit-named columns are the fitted ones.
    const SampleFile later = read("t," + z + "," + x + "," + y + "\n9,3,1,2\n");
    EXPECT_EQ(later.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}})) << x;
    EXPECT_EQ(later.unit, info.unit) << x;
    // Columns chosen otherwise: the header says nothing of their unit.
    EXPECT_EQ(read("t," + x + "," + y + "," + z + "\n9,1,2,3\n", {"1", "2", "3"}).unit,
              Unit::unknown);
    // JSON keys by the header's rule, their unit too.
    const SampleFile json =
        read("{\"t\": 9, \"" + x + "\": 1, \"" + y + "\": 2, \"" + z + "\": 3}\n{\"" + x +
             "\": 4, \"" + y + "\": 5, \"" + z + "\": 6}\n");
    EXPECT_EQ(json.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}, {4, 5, 6}})) << x;
    EXPECT_EQ(json.unit, info.unit) << x;
    EXPECT_EQ(json.unit_source, "its JSON keys name the values " + x + ", " + y + ", " + z);
  }
  for (const char* text : {"x,y,z\n1,2,3\n", "mx,my,mz\n1,2,3\n", "x_uT,y_uT,z\n1,2,3\n", "1,2,3\n",
                           "mx_raw,my_raw,mz_raw\n1,2,3\n"}) {
    EXPECT_EQ(read(text).unit, Unit::unknown) << text;
  }
  EXPECT_EQ(read("Raw:1,2,3,4,5,6,7,8,9\n").unit, Unit::microtesla);
  for (const char* text : {"{\"x\": 1, \"y\": 2, \"z\": 3}\n", "{\"mag\": [1, 2, 3]}\n",
                           "{\"mx_raw\": 1, \"my_raw\": 2, \"mz_raw\": 3}\n"})
    EXPECT_EQ(read(text).unit, Unit::unknown) << text;
  EXPECT_EQ(
      read("{\"m\": {\"x_mG\": 1, \"y_mG\": 2, \"z_mG\": 3}}\n", {"m.x_mG", "m.y_mG", "m.z_mG"})
          .unit,
      Unit::milligauss);
  try {
    read("{\"mx_uT\": 1, \"my_mG\": 2, \"mz_uT\": 3}\n", {}, true);
    FAIL() << "read JSON values in two units";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 1U);
    EXPECT_NE(std::string(error.what())
                  .find("the JSON keys (line 1) name the fitted values mx_uT, "
                        "my_mG, mz_uT in different units"),
              std::string::npos)
        << error.what();
  }
  try {
    read("x_uT,y_mG,z_uT\n1,2,3\n", {}, true);
    FAIL() << "read columns in two units";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 1U);
    EXPECT_NE(std::string(error.what()).find("x_uT, y_mG, z_uT in different units"),
              std::string::npos)
        << error.what();
  }
}

// A unit suffix is read as --units reads a unit (any case, any spelling of the unit table),
// after x, y, z or after a name the magnetometer-column table knows (mx, mag_x, compass_x, ...).
TEST(SampleFile, AUnitSuffixIsReadInAnyCaseAfterAnyMagnetometerColumnName) {
  struct Case {
    const char* header;
    Unit unit;
  };
  const Case cases[] = {
      {"x_ut,y_ut,z_ut", Unit::microtesla},
      {"X_UT,Y_UT,Z_UT", Unit::microtesla},
      {"x_microtesla,y_microtesla,z_microtesla", Unit::microtesla},
      {"mx_uT,my_uT,mz_uT", Unit::microtesla},
      {"mx_ut,my_ut,mz_ut", Unit::microtesla},
      {"mag_x_mG,mag_y_mG,mag_z_mG", Unit::milligauss},
      {"MagX_gauss,MagY_gauss,MagZ_gauss", Unit::gauss},
      {"compass_x_counts,compass_y_counts,compass_z_counts", Unit::counts},
      {"t,ax,mx_\xc2\xb5T,my_\xc2\xb5T,mz_\xc2\xb5T", Unit::microtesla},
  };
  for (const Case& c : cases) {
    const std::string header = c.header;
    const bool wide = header.rfind("t,", 0) == 0;
    const SampleFile file = read(header + (wide ? "\n8,9,1,2,3\n" : "\n1,2,3\n"));
    EXPECT_EQ(file.unit, c.unit) << header;
    EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}})) << header;
  }
  try {
    read("mx_uT,my_mG,mz_uT\n1,2,3\n", {}, true);
    FAIL() << "read columns in two units";
  } catch (const SampleFileError& error) {
    EXPECT_NE(std::string(error.what()).find("mx_uT, my_mG, mz_uT in different units"),
              std::string::npos)
        << error.what();
  }
}

// What a sketch prints and `cat /dev/ttyUSB0 > cap.txt` saves: read as magcald's ascii decoder
// reads it (protocol/FORMAT.md), the values as written.
TEST(SampleFile, ReadsLinesWithAxisLabelsAsTheAsciiDecoderDoes) {
  const std::vector<ReadCase> cases = {
      {"X: Y: Z: with a unit word", "X: 12  Y: -5  Z: 300  uT\n", {}, {{12, -5, 300}}},
      {"x= y= z=", "x=12 y=-5 z=300\nx=1 y=2 z=3\n", {}, {{12, -5, 300}, {1, 2, 3}}},
      {"a line label", "Mag: -163, 64, 1\n", {}, {{-163, 64, 1}}},
      {"glued labels, CRLF", "X:12 Y:-5 Z:300\r\nX:1 Y:2 Z:3\r\n", {}, {{12, -5, 300}, {1, 2, 3}}},
      {"labels out of order", "z=300 x=12 y=-5\n", {}, {{12, -5, 300}}},
      {"prefixed labels", "mx=1 my=2 mz=3\nmx=4 my=5 mz=6\n", {}, {{1, 2, 3}, {4, 5, 6}}},
      {"prefixed labels with colons", "magX: 4, magY: 5, magZ: 6\n", {}, {{4, 5, 6}}},
      {"brackets", "(12, -5, 300)\n[1|2|3]\n", {}, {{12, -5, 300}, {1, 2, 3}}},
      {"';' between labelled items", "X: 1; Y: 2; Z: 3\n", {}, {{1, 2, 3}}},
      {"timestamps", "12:01:02.345 -> X: 1 Y: 2 Z: 3\n", {}, {{1, 2, 3}}},
      {"a sketch's banner and details before them",
       "HMC5883 Magnetometer Test\nSensor: HMC5883\nResolution: 0.20 uT\n"
       "X: -2.45  Y: 21.82  Z: -38.47  uT\n",
       {},
       {{-2.45, 21.82, -38.47}}},
  };
  for (const ReadCase& c : cases) {
    const SampleFile file = read(c.text, c.columns);
    EXPECT_EQ(file.samples, c.expected) << c.legend;
    EXPECT_EQ(file.labelled_samples, c.expected.size()) << c.legend;
    EXPECT_EQ(file.unit, Unit::unknown) << c.legend;  // "uT" is ignored, as by the decoder
  }
  EXPECT_EQ(read(cases.back().text).ignored_lines, 2U);
  EXPECT_TRUE(read(cases.back().text).header.has_value());
  // A header naming x_uT before labelled lines names none of their columns, so no unit.
  EXPECT_EQ(read("x_uT,y_uT,z_uT\nX: 1 Y: 2 Z: 3\n").unit, Unit::unknown);
  EXPECT_EQ(read("x_uT,y_uT,z_uT\n1,2,3\n").unit, Unit::microtesla);
  // A tagged line the grammar refuses is read past as before; so is MotionCal's Uni:.
  const SampleFile refused =
      read("Heading: 96.41\nX: 1 Y: 2\nUni:1,2,3\nCal1:1,2,3\nCal2:1,2,3\n1 2 3\n");
  EXPECT_EQ(refused.ignored_lines, 5U);
  EXPECT_EQ(refused.labelled_samples, 0U);
  EXPECT_EQ(refused.samples, (std::vector<Eigen::Vector3d>{{1, 2, 3}}));
}

// Columns chosen for data lines say nothing of labelled ones: a file of both is refused, and so
// is --columns with labelled lines, both even with skip_bad.
TEST(SampleFile, LabelledLinesMixedWithDataLinesOrWithColumnsAreRefused) {
  for (const bool skip_bad : {false, true}) {
    for (const std::string text :
         {"X: 4 Y: 5 Z: 6\n1,2,3\n", "1 2 3\n4 5 6\nX: 4 Y: 5 Z: 6\nX: 7 Y: 8 Z: 9\n"}) {
      SCOPED_TRACE(text);
      try {
        read(text, {}, skip_bad);
        FAIL() << "read a mixed file";
      } catch (const SampleFileError& error) {
        EXPECT_NE(std::string(error.what()).find("lines with axis labels (from line"),
                  std::string::npos)
            << error.what();
      }
    }
    try {
      read("X: 4 Y: 5 Z: 6\n", {"1", "2", "3"}, skip_bad);
      FAIL() << "read labelled lines by --columns";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), 1U);
      EXPECT_NE(std::string(error.what()).find("--columns"), std::string::npos) << error.what();
    }
  }
}

// A sketch that prints two sensors as two tagged records sends two sensors' samples: one fit of
// them all would be of neither, so the file is refused, naming both tags.
TEST(SampleFile, LabelledLinesOfTwoRecordsAreRefusedAsTwoSensors) {
  for (const bool skip_bad : {false, true}) {
    try {
      read("Mag: 1, 2, 3\nAcc: 0.1, 0.2, 9.8\nMag: 4, 5, 6\n", {}, skip_bad);
      FAIL() << "read two records as one sensor";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), 2U);
      EXPECT_NE(std::string(error.what())
                    .find("line 2 has the tag 'Acc:' and 2 lines (from line 1) the tag 'Mag:'"),
                std::string::npos)
          << error.what();
    }
  }
  EXPECT_EQ(read("Mag: 1, 2, 3\nMag: 4, 5, 6\n").samples.size(), 2U);
}

// A serial glitch: one line of another record among thousands of the capture's. A bad line,
// skipped and counted with skip_bad; without it an error that names --skip-bad.
TEST(SampleFile, ALabelledLineOfAnotherTagAmongThousandsIsABadLine) {
  std::string text;
  for (int i = 0; i < 5000; ++i) {
    if (i == 2500) text += "Acc: 0.12, -0.30, 9.81\n";
    text += "Mag: " + std::to_string(i) + ", 2, 3\n";
  }
  const SampleFile skipped = read(text, {}, true);
  EXPECT_EQ(skipped.samples.size(), 5000U);
  EXPECT_EQ(skipped.labelled_samples, 5000U);
  EXPECT_EQ(skipped.skipped_lines, 1U);
  EXPECT_EQ(skipped.samples[2500], Eigen::Vector3d(2500, 2, 3));  // the Acc: line is not fitted
  ASSERT_EQ(skipped.warnings.size(), 1U);
  EXPECT_NE(skipped.warnings[0].find("line 2501 has the tag 'Acc:'"), std::string::npos)
      << skipped.warnings[0];
  try {
    read(text);
    FAIL() << "read a line of another record without --skip-bad";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 2501U);
    EXPECT_NE(std::string(error.what()).find("--skip-bad"), std::string::npos) << error.what();
  }
  // The glitch as the capture's second line: the record is the first tag seen on two lines.
  const SampleFile second = read("Mag: 1, 2, 3\nAcc: 0, 0, 9.8\n" + text, {}, true);
  EXPECT_EQ(second.samples.size(), 5001U);
  EXPECT_EQ(second.skipped_lines, 2U);
  // A torn first line and a glitch: the first kept with its warning, the glitch skipped.
  const SampleFile torn = read("ag: 7, 8, 9\n" + text, {}, true);
  EXPECT_EQ(torn.samples.size(), 5001U);
  EXPECT_EQ(torn.samples.front(), Eigen::Vector3d(7, 8, 9));
  EXPECT_EQ(torn.skipped_lines, 1U);
  EXPECT_EQ(torn.warnings.size(), 2U);
}

// A sketch printing two sensors alternates their records through the file: a second tag on
// more than a small share of the lines is two sensors, refused even with skip_bad, whichever
// tag comes first.
TEST(SampleFile, TwoTagsThroughTheFileAreTwoSensorsEvenWithSkipBad) {
  std::string mag_first;
  std::string acc_first = "Acc: 0, 0, 9.8\nAcc: 0, 0, 9.8\n";
  for (int i = 0; i < 5000; ++i) {
    const std::string mag = "Mag: " + std::to_string(i) + ", 2, 3\n";
    mag_first += mag + (i % 10 == 0 ? "Acc: 0.1, 0.2, 9.8\n" : "");
    acc_first += mag;
  }
  for (const std::string& text : {mag_first, acc_first}) {
    for (const bool skip_bad : {false, true}) {
      try {
        read(text, {}, skip_bad);
        ADD_FAILURE() << "read two records as one sensor, skip_bad " << skip_bad;
      } catch (const SampleFileError& error) {
        EXPECT_NE(std::string(error.what()).find("likely two sensors"), std::string::npos)
            << error.what();
      }
    }
  }
}

// Adafruit's HMC5883L example sketch prints its sensor's details in setup, then the samples.
TEST(SampleFile, ASketchsBannerBeforeTheDataIsReadPast) {
  const std::string banner =
      "HMC5883 Magnetometer Test\n\n"
      "------------------------------------\n"
      "Sensor:       HMC5883\n"
      "Driver Ver:   1\n"
      "Unique ID:    12345\n"
      "Max Value:    800.00 uT\n"
      "Min Value:    -800.00 uT\n"
      "Resolution:   0.20 uT\n"
      "------------------------------------\n\n";
  const SampleFile file = read(banner + "X: 12.27  Y: -5.00  Z: 30.41  uT\nX: 1  Y: 2  Z: 3  uT\n");
  EXPECT_EQ(file.samples, (std::vector<Eigen::Vector3d>{{12.27, -5, 30.41}, {1, 2, 3}}));
  EXPECT_EQ(file.ignored_lines, 8U);  // 2 rules, 6 details; the title line is a header
  // Before plain data lines too, without a header.
  EXPECT_EQ(read("Max Value: 800.00 uT\nDriver Ver: 1\n1 2 3\n").samples.size(), 1U);
  // After the data began, such a line is bad as before.
  for (const std::string text :
       {"1 2 3\nMax Value: 800.00 uT\n4 5 6\n",
        "X: 1 Y: 2 Z: 3\nMax Value: 800.00 uT\nX: 4 Y: 5 Z: 6\n", "1 2 3\n-----\n4 5 6\n"}) {
    SCOPED_TRACE(text);
    EXPECT_THROW(read(text), SampleFileError);
    EXPECT_EQ(read(text, {}, true).skipped_lines, 1U);
  }
}

// `cat /dev/ttyUSB0 > cap.txt` starts mid-line: a torn first line, of another tag or without
// its label, is kept with a warning, not taken for a second sensor or form.
TEST(SampleFile, ATornFirstLineOfALabelledCaptureIsKeptWithAWarning) {
  for (const std::string first : {"ag: -163, 64, 1\n", "-163, 64, 1\n"}) {
    SCOPED_TRACE(first);
    const SampleFile file = read(first + "Mag: 4, 5, 6\nMag: 7, 8, 9\n");
    EXPECT_EQ(file.samples.size(), 3U);
    ASSERT_EQ(file.warnings.size(), 1U);
    EXPECT_NE(file.warnings[0].find("torn first line"), std::string::npos) << file.warnings[0];
  }
}

// Raw: lines are 0.1 uT, plain lines of no known unit: one fit cannot take both.
TEST(SampleFile, AFileMixingMotionCalRawAndPlainLinesIsRefused) {
  try {
    read("Raw:0,0,0,0,0,0,7,8,9\n0,0,0,0,0,0,4,5,6\nRaw:0,0,0,0,0,0,1,2,3\n");
    FAIL() << "read a mixed file";
  } catch (const SampleFileError& error) {
    EXPECT_NE(std::string(error.what()).find("mixes 2 MotionCal Raw: lines (0.1 uT each) with 1"),
              std::string::npos)
        << error.what();
  }
}

// A Raw: line cut short ("Raw:10,20,8192") has no magnetometer fields: taking its first three
// numbers would fit the accelerometer. It is bad, as `magcal decode` has it.
TEST(SampleFile, AMotionCalRawLineWithoutItsNineFieldsIsBad) {
  const std::string nine = "Raw:1,2,3,4,5,6,7,8,9\n";
  for (const std::string& text : {std::string("Raw:10,20,8192\n") + nine, nine + "Raw:10,20,8192\n",
                                  nine + "Raw:1,2,3,4,5,6,7,8,9,10\n", nine + "Raw:\n"}) {
    SCOPED_TRACE(text);
    const std::size_t line = text.starts_with(nine) ? 2 : 1;
    const std::size_t fields = text.find("10\n") != std::string::npos     ? 10
                               : text.find("Raw:\n") != std::string::npos ? 0
                                                                          : 3;
    try {
      read(text);
      ADD_FAILURE() << "read";
    } catch (const SampleFileError& e) {
      EXPECT_EQ(e.line(), line);
      EXPECT_EQ(std::string(e.what()),
                "line " + std::to_string(line) + ": a MotionCal Raw: line has 9 fields, this one " +
                    std::to_string(fields) + " (--skip-bad skips such lines)");
    }
    const SampleFile skipped = read(text, {}, true);
    EXPECT_EQ(skipped.samples, (std::vector<Eigen::Vector3d>{{0.7, 0.8, 0.9}}));  // 0.1 uT
    EXPECT_EQ(skipped.skipped_lines, 1U);
    EXPECT_TRUE(skipped.warnings.empty());
  }
}

TEST(SampleFile, ReadsJsonLines) {
  const std::vector<ReadCase> cases = {
      {"flat keys",
       "{\"t\": 1, \"mx\": 1, \"my\": 2, \"mz\": 3}\n{\"mx\":4,\"my\":5,\"mz\":6}\n",
       {},
       {{1, 2, 3}, {4, 5, 6}}},
      // The header's rule: bare axis letters, past a time key.
      {"x, y, z keys", "{\"t\": 1, \"x\": -163, \"y\": 64, \"z\": 1}\n", {}, {{-163, 64, 1}}},
      {"X_uT keys", "{\"t\": 1, \"X_uT\": 4, \"Y_uT\": 5, \"Z_uT\": 6}\n", {}, {{4, 5, 6}}},
      {"array under mag", "{\"acc\": [0, 0, 1], \"mag\": [1.5, -2, 3]}\n", {}, {{1.5, -2, 3}}},
      {"object under magnetometer",
       "{\"magnetometer\": {\"x\": 1, \"y\": 2, \"z\": 3}}\n",
       {},
       {{1, 2, 3}}},
      {"keys named by --columns", "{\"u\": 1, \"v\": 2, \"w\": 3}\n", {"u", "v", "w"}, {{1, 2, 3}}},
      {"nested keys named by --columns",
       "{\"imu\": {\"m\": {\"x\": 1, \"y\": 2, \"z\": 3}}}\n",
       {"imu.m.x", "imu.m.y", "imu.m.z"},
       {{1, 2, 3}}},
  };
  for (const ReadCase& c : cases) {
    EXPECT_EQ(read(c.text, c.columns).samples, c.expected) << c.legend;
  }
  EXPECT_THROW(read("{\"ax\": 1, \"ay\": 2, \"az\": 3}\n"), SampleFileError);
  EXPECT_THROW(read("{\"mx\": 1, \"my\": 2, \"mz\": 3}\n{\"mx\": 1, \"my\": \"two\"}\n"),
               SampleFileError);
  const SampleFile skipped =
      read("{\"mx\": 1, \"my\": 2, \"mz\": 3}\n{broken\n{\"mx\": null, \"my\": 2, \"mz\": 3}\n", {},
           true);
  EXPECT_EQ(skipped.samples.size(), 1U);
  EXPECT_EQ(skipped.skipped_lines, 2U);
}

// The general way takes a line by the first of its steps whose form it meets, in one order:
// timestamp dropped, comment, JSON, labels, a ';' file seen, record tag, banner, header or
// metadata, decimal commas, columns, sample. Each row is a file where two steps could both take
// a line, and what the earlier one makes of it.
TEST(SampleFile, EachLineIsTakenByTheFirstStepWhoseFormItMeets) {
  struct StepCase {
    const char* legend;
    const char* text;
    std::vector<Eigen::Vector3d> samples;
    std::size_t ignored_lines;
    std::size_t header_names;  // 0: no header
    const char* chip;
  };
  const std::vector<StepCase> cases = {
      {"a timestamp is dropped before the comment is seen",
       "12:01:02.345 -> # chip: qmc5883l\n1 2 3\n4 5 6\n",
       {{1, 2, 3}, {4, 5, 6}},
       0,
       0,
       "qmc5883l"},
      {"a timestamp is dropped before the JSON object is seen",
       "12:01:02.345 -> {\"mx\": 1, \"my\": 2, \"mz\": 3}\n",
       {{1, 2, 3}},
       0,
       0,
       ""},
      {"labels before the ';' test: not a spreadsheet's line",
       "X: 1; Y: 2; Z: 3\n",
       {{1, 2, 3}},
       0,
       0,
       ""},
      {"the ';' test before the header's: its names split on ';'",
       "mx;my;mz\n1,5;2,5;3,5\n",
       {{1.5, 2.5, 3.5}},
       0,
       3,
       ""},
      {"a tag before the ';' test: a line read past for its tag sets no separator",
       "Status: ok; 50 Hz\n1.5,2.5,3.5\n",
       {{1.5, 2.5, 3.5}},
       1,
       0,
       ""},
      {"a banner before the first line's header test",
       "Max Value: 800.00 uT\nx,y,z\n1,2,3\n",
       {{1, 2, 3}},
       1,
       3,
       ""},
      {"a metadata pair before the header, the header again after the data",
       "Fs,50.00\nx,y,z\n1,2,3\nx,y,z\n4,5,6\n",
       {{1, 2, 3}, {4, 5, 6}},
       2,
       3,
       ""},
      {"Raw: lines by MotionCal's columns, in uT, their commas no decimal commas",
       "Raw:1,2,3,4,5,6,70,80,90\nRaw:1,2,3,4,5,6,-10,0,10\n",
       {{7, 8, 9}, {-1, 0, 1}},
       0,
       0,
       ""},
  };
  for (const StepCase& row : cases) {
    SCOPED_TRACE(row.legend);
    const SampleFile file = read(row.text);
    EXPECT_EQ(file.samples, row.samples);
    EXPECT_EQ(file.ignored_lines, row.ignored_lines);
    EXPECT_EQ(file.header ? file.header->size() : 0U, row.header_names);
    EXPECT_EQ(file.chip, row.chip);
  }
}

}  // namespace
}  // namespace magcal::input
