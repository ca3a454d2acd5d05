// The reader streams through one buffer of kMaxLineBytes: lines that straddle a refill, a file
// many buffers long, short reads from a pipe, a line too long to hold. Every source (text,
// istream, a real file, a FIFO, gzip written by zlib) must give the samples libc's strtod reads
// from the same lines.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "temp_dir.hpp"
#include "text_files.hpp"

#include "magcal/input/sample_file.hpp"

namespace magcal::input {
namespace {

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::write_gzip;
using magcal::testing::write_text;

// Lines of varying length (padding and comments between them), so the buffer's refills fall
// inside lines, at line ends and inside comments. `bytes` is a lower bound on the text's size.
std::string varied_file(std::size_t bytes) {
  std::string text = "mx,my,mz\n";
  unsigned state = 12345;
  const auto next = [&state] {
    state = state * 1103515245u + 12345u;
    return (state >> 8) % 100000;
  };
  while (text.size() < bytes) {
    char line[128];
    std::snprintf(line, sizeof line, "%*s%.3f, %u.%02u,%d.5\n", static_cast<int>(next() % 7), "",
                  -200.0 + static_cast<double>(next()) / 97.0, next(), next() % 100,
                  static_cast<int>(next()) - 50000);
    text += line;
    if (next() % 53 == 0) text += "# a comment line " + std::string(next() % 300, '=') + "\n";
  }
  return text;
}

// The samples libc reads from the same text: strtod on the three comma-separated fields of
// every line that is not the header or a comment.
std::vector<Eigen::Vector3d> strtod_samples(const std::string& text) {
  std::vector<Eigen::Vector3d> out;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);  // the header
  while (std::getline(in, line)) {
    if (line.find('#') != std::string::npos) continue;
    const char* p = line.c_str();
    char* end = nullptr;
    Eigen::Vector3d m;
    for (int axis = 0; axis < 3; ++axis) {
      m[axis] = std::strtod(p, &end);
      p = end;
      while (*p == ',' || *p == ' ') ++p;
    }
    out.push_back(m);
  }
  return out;
}

void expect_same_samples(const SampleFile& file, const std::vector<Eigen::Vector3d>& expected) {
  ASSERT_EQ(file.samples.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    ASSERT_EQ(file.samples[i], expected[i]) << "sample " << i;
  }
}

TEST(LineStream, EverySourceReadsAFileManyBuffersLongLikeStrtod) {
  const std::string text = varied_file(5 * kMaxLineBytes + 123);
  const std::vector<Eigen::Vector3d> expected = strtod_samples(text);
  ASSERT_GT(expected.size(), 20000u);  // ~30 bytes a line over five buffers
  const TempDir dir("magcal-input");
  const fs::path plain = dir.path() / "samples.csv";
  write_text(plain, text);
  const fs::path packed = dir.path() / "samples.csv.gz";
  write_gzip(packed, text);
  std::istringstream stream(text);
  const SampleFileOptions options;
  for (const auto& [legend, file] :
       {std::pair{"text", read_sample_text(text, options)},
        std::pair{"istream", read_sample_file(stream, options)},
        std::pair{"file", read_sample_path(plain.string(), options)},
        std::pair{"gzip", read_sample_path(packed.string(), options)}}) {
    SCOPED_TRACE(legend);
    expect_same_samples(file, expected);
    EXPECT_EQ(file.skipped_lines, 0u);
    ASSERT_TRUE(file.header.has_value());
    EXPECT_EQ(file.header->at(0), "mx");
  }
}

TEST(LineStream, ShortReadsFromAPipeSplitNothingWrongly) {
  // A byte order mark and a header arriving one byte per write, then lines in odd pieces: the
  // reader sees whatever read() returns.
  const std::string text = "\xEF\xBB\xBF" + varied_file(3 * kMaxLineBytes);
  const std::vector<Eigen::Vector3d> expected = strtod_samples(text.substr(3));
  const TempDir dir("magcal-input");
  const fs::path fifo = dir.path() / "pipe";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  std::thread writer([&] {
    std::FILE* out = std::fopen(fifo.c_str(), "wb");
    if (out == nullptr) return;
    std::setvbuf(out, nullptr, _IONBF, 0);
    std::size_t at = 0;
    std::size_t piece = 1;
    while (at < text.size()) {
      const std::size_t n = std::min(piece, text.size() - at);
      std::fwrite(text.data() + at, 1, n, out);
      at += n;
      piece = at < 64 ? 1 : (piece * 7 + 3) % 9001 + 1;
    }
    std::fclose(out);
  });
  const SampleFile file = read_sample_path(fifo.string(), {});
  writer.join();
  expect_same_samples(file, expected);
  ASSERT_TRUE(file.header.has_value());
  EXPECT_EQ(file.header->at(0), "mx");  // the mark did not glue onto the first name
}

TEST(LineStream, ALineTooLongToHoldIsMalformedAndSkipBadReadsOnAfterIt) {
  const std::string text = "1 2 3\n" + std::string(kMaxLineBytes + 10, '7') + "\n4 5 6\n" +
                           std::string(3 * kMaxLineBytes, ' ') + "8\n7 8 9\n1 abc 3\n";
  try {
    read_sample_text(text, {});
    ADD_FAILURE() << "a line of " << kMaxLineBytes + 10 << " bytes was taken";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 2u);
    EXPECT_NE(std::string(error.what()).find("line 2: longer than"), std::string::npos)
        << error.what();
  }
  SampleFileOptions skip;
  skip.skip_bad = true;
  const SampleFile file = read_sample_text(text, skip);
  ASSERT_EQ(file.samples.size(), 3u);
  EXPECT_EQ(file.samples[1], Eigen::Vector3d(4, 5, 6));
  EXPECT_EQ(file.samples[2], Eigen::Vector3d(7, 8, 9));
  EXPECT_EQ(file.skipped_lines, 3u);  // two long lines and "1 abc 3"
  // Line numbers after the long lines still count every line.
  skip.skip_bad = false;
  try {
    read_sample_text(text.substr(6 + kMaxLineBytes + 11), skip);  // from "4 5 6"
    ADD_FAILURE() << "no error";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(error.line(), 2u);
  }
}

TEST(LineStream, ALineOfTheLongestLengthIsReadAndOneByteMoreIsNot) {
  const auto padded = [](std::size_t bytes) { return "1 2 3" + std::string(bytes - 5, ' '); };
  for (const std::string& last : {std::string("\n"), std::string()}) {
    SCOPED_TRACE(last.empty() ? "the last line, no newline" : "a line and its newline");
    const SampleFile longest = read_sample_text("4 5 6\n" + padded(kMaxLineBytes) + last, {});
    ASSERT_EQ(longest.samples.size(), 2u);
    EXPECT_EQ(longest.samples[1], Eigen::Vector3d(1, 2, 3));
    EXPECT_THROW(read_sample_text("4 5 6\n" + padded(kMaxLineBytes + 1) + last, {}),
                 SampleFileError);
  }
}

// Each named on line 1 by its first bytes, through every source, and not read as lines.
TEST(LineStream, Utf16TextIsRefusedByItsFirstBytes) {
  const TempDir dir("magcal-input");
  struct Case {
    const char* legend;
    std::string start;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"UTF-16 little-endian", "\xFF\xFE", "line 1: the file is UTF-16 text"},
      {"UTF-16 big-endian", "\xFE\xFF", "line 1: the file is UTF-16 text"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.legend);
    const std::string text = c.start + "1 2 3\n4 5 6\n";
    const fs::path path = dir.path() / "samples.txt";
    write_text(path, text);
    std::istringstream stream(text);
    for (const auto& read : std::vector<std::function<SampleFile()>>{
             [&] { return read_sample_text(text, {}); },
             [&] { return read_sample_file(stream, {}); },
             [&] { return read_sample_path(path.string(), {}); }}) {
      try {
        read();
        ADD_FAILURE() << "read as text";
      } catch (const SampleFileError& error) {
        EXPECT_EQ(error.line(), 1u);
        EXPECT_TRUE(std::string(error.what()).starts_with(c.message)) << error.what();
        EXPECT_FALSE(error.binary_capture());
      }
    }
  }
}

// gzip is told by its magic bytes, not by a name: a file of any name, a stream and text in
// memory are inflated alike, and gzip inside gzip is named, with what to do.
TEST(LineStream, GzipDataIsReadByItsMagicBytesFromEverySource) {
  const TempDir dir("magcal-input");
  const std::string text = varied_file(2 * kMaxLineBytes);
  const std::vector<Eigen::Vector3d> expected = strtod_samples(text);
  const fs::path upper = dir.path() / "SAMPLES.CSV.GZ";
  write_gzip(upper, text);
  const fs::path unnamed = dir.path() / "samples.txt";
  write_gzip(unnamed, text);
  const std::string packed = magcal::testing::read_text(upper);
  ASSERT_TRUE(packed.starts_with("\x1F\x8B"));
  std::istringstream stream(packed);
  for (const auto& [legend, file] :
       {std::pair{"upper-case name", read_sample_path(upper.string(), {})},
        std::pair{"no .gz name", read_sample_path(unnamed.string(), {})},
        std::pair{"istream", read_sample_file(stream, {})},
        std::pair{"text", read_sample_text(packed, {})}}) {
    SCOPED_TRACE(legend);
    expect_same_samples(file, expected);
  }
  const fs::path twice = dir.path() / "samples.csv.gz.gz";
  write_gzip(twice, packed);
  try {
    read_sample_path(twice.string(), {});
    ADD_FAILURE() << "read";
  } catch (const SampleFileError& error) {
    EXPECT_EQ(std::string(error.what()),
              "line 1: the data is gzip-compressed twice (gzip data inside gzip data); "
              "decompress it once first (gunzip)");
  }
}

// A bare CR ends a line as LF and CRLF do: old Mac tools and some serial terminals write it.
// The same lines with any of the three ends give the same samples and the same line numbers,
// also when a read ends between a CR and its LF (one byte a read, through a FIFO-like stream).
TEST(LineStream, BareCrAndCrlfEndLinesAsLfDoes) {
  const std::string lf = varied_file(kMaxLineBytes + 1000) + "1,x,3\n";
  const auto with_ends = [&lf](std::string_view end) {
    std::string out;
    for (const char c : lf) out += c == '\n' ? std::string(end) : std::string(1, c);
    return out;
  };
  const std::size_t bad_line = static_cast<std::size_t>(std::count(lf.begin(), lf.end(), '\n'));
  const std::string good = lf.substr(0, lf.size() - 6);
  const std::vector<Eigen::Vector3d> expected = strtod_samples(good);
  const TempDir dir("magcal-input");
  for (const std::string_view end : {"\n", "\r", "\r\n"}) {
    SCOPED_TRACE(end == "\r" ? "CR" : end == "\n" ? "LF" : "CRLF");
    const std::string text = with_ends(end);
    const fs::path path = dir.path() / "samples.csv";
    write_text(path, text);
    SampleFileOptions skip;
    skip.skip_bad = true;
    const SampleFile file = read_sample_path(path.string(), skip);
    expect_same_samples(file, expected);
    EXPECT_EQ(file.skipped_lines, 1u);
    try {
      read_sample_text(text, {});
      ADD_FAILURE() << "the bad last line was read";
    } catch (const SampleFileError& error) {
      EXPECT_EQ(error.line(), bad_line) << error.what();
    }
  }
  // CRLF split between two reads: one line end, not an empty line between two.
  const SampleFile crlf =
      read_sample_text(std::string(kMaxLineBytes - 5, ' ') + "1,2,3\r\n4,5,6\r\n", {});
  ASSERT_EQ(crlf.samples.size(), 2u);
  EXPECT_EQ(crlf.samples[1], Eigen::Vector3d(4, 5, 6));
  // Mixed ends, as a terminal that sent CR between LF lines leaves them.
  const SampleFile mixed = read_sample_text("1,2,3\r4,5,6\n7,8,9\r\n1,1,1", {});
  EXPECT_EQ(mixed.samples.size(), 4u);
}

// An interrupted capture ends mid-line, without a line end: that line is left out with a
// warning naming it and counted as skipped. A bad line that does end, or a last line with more
// fields than the data lines, is an error that says --skip-bad would skip it.
TEST(LineStream, ATornLastLineIsLeftOutWithAWarning) {
  for (const char* torn : {"7,8", "7,8,", "7,8,-", "{\"x\": 7, \"y"}) {
    SCOPED_TRACE(torn);
    const bool json = torn[0] == '{';
    const std::string lines =
        json ? "{\"x\": 1, \"y\": 2, \"z\": 3}\n{\"x\": 4, \"y\": 5, \"z\": 6}\n"
             : "mx,my,mz\n1,2,3\n4,5,6\n";
    const SampleFile file = read_sample_text(lines + torn, {});
    ASSERT_EQ(file.samples.size(), 2u);
    EXPECT_EQ(file.samples[1], Eigen::Vector3d(4, 5, 6));
    EXPECT_EQ(file.skipped_lines, 1u);
    ASSERT_EQ(file.warnings.size(), 1u);
    const std::string line = json ? "line 3: " : "line 4: ";
    EXPECT_TRUE(file.warnings[0].starts_with(line + "left out: the last line has no line end and "
                                                    "is cut short ("))
        << file.warnings[0];
  }
  for (const char* ended :
       {"mx,my,mz\n1,2,3\n7,8\n", "mx,my,mz\n1,2,3\n7,8\n4,5,6", "mx,my,mz\n1,2,3\n4,5,6,7"}) {
    SCOPED_TRACE(ended);
    try {
      read_sample_text(ended, {});
      ADD_FAILURE() << "read";
    } catch (const SampleFileError& error) {
      EXPECT_TRUE(error.bad_line());
      EXPECT_TRUE(std::string(error.what()).ends_with(" (--skip-bad skips such lines)"))
          << error.what();
    }
  }
}

TEST(LineStream, ALastLineWithoutANewlineIsASample) {
  const SampleFile file = read_sample_text("1 2 3\n4 5 6", {});
  ASSERT_EQ(file.samples.size(), 2u);
  EXPECT_EQ(file.samples[1], Eigen::Vector3d(4, 5, 6));
  std::istringstream empty("");
  EXPECT_TRUE(read_sample_file(empty, {}).samples.empty());
  const SampleFile only_bom = read_sample_text("\xEF\xBB", {});  // shorter than a mark
  EXPECT_TRUE(only_bom.samples.empty());
}

}  // namespace
}  // namespace magcal::input
