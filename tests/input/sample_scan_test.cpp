// scan_sample_path: the reader of read_sample_path, its samples handed on in chunks instead of
// kept. Table-driven: each row a file, and the scan must make of it what read_sample_path makes
// (samples in order, counts, warnings, columns, errors), the samples through one buffer.
#include <sys/stat.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <string>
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

// `count` sample lines under a header, every 97th line a comment, so the chunks' ends fall
// anywhere among the lines.
std::string long_file(std::size_t count) {
  std::string text = "t,mx,my,mz\n";
  for (std::size_t i = 0; i < count; ++i) {
    char line[96];
    std::snprintf(line, sizeof line, "%zu,%.2f,%.3f,%zu\n", i,
                  -200.0 + 0.25 * static_cast<double>(i % 1601),
                  0.001 * static_cast<double>(i % 7919), i % 613);
    text += line;
    if (i % 97 == 0) text += "# turned the board\n";
  }
  return text;
}

// What a scan handed on: the samples in order and where each chunk began.
struct Scanned {
  SampleScan scan;
  std::vector<Eigen::Vector3d> samples;
  std::vector<std::size_t> chunk_sizes;
  std::vector<const Eigen::Vector3d*> chunk_data;
};

Scanned scan(const fs::path& path, const SampleFileOptions& options) {
  Scanned out;
  out.scan = scan_sample_path(path.string(), options, [&](std::span<const Eigen::Vector3d> chunk) {
    out.samples.insert(out.samples.end(), chunk.begin(), chunk.end());
    out.chunk_sizes.push_back(chunk.size());
    out.chunk_data.push_back(chunk.data());
  });
  return out;
}

struct ScanCase {
  const char* legend;
  const char* name;  // ".gz" at the end: written gzip-compressed
  std::string text;
  std::vector<std::string> columns = {};
  bool skip_bad = false;
};

TEST(SampleScan, HandsOnWhatReadSamplePathKeepsInOrderWithItsCounts) {
  const std::vector<ScanCase> cases = {
      {"plain", "plain.txt", "1 2 3\n4 5 6\n7 8 9\n"},
      {"empty", "empty.txt", ""},
      {"only comments", "comments.txt", "# nothing yet\n\n"},
      {"metadata, header by name", "logger.csv",
       "Fs,50.00\nInitialization time,60\nax,ay,az,mx,my,mz\n0,0,1,10,20,30\n0,0,1,11,21,31\n"},
      {"accelerometer columns warned", "acc.csv", "ax,ay,az,mx\n1,2,3,4\n", {"1", "2", "3"}},
      {"bad lines skipped", "bad.txt", "1 2 3\n4 abc 6\nnan 1 2\n1 2\n7 8 9\n", {}, true},
      {"serial monitor and MotionCal", "serial.txt",
       "12:01:02.345 -> Raw:0,0,0,0,0,0,1,2,3\nRaw:0,0,0,0,0,0,7,8,9\nUni:1,2,3\n"},
      {"JSON lines", "json.txt", "{\"mag\": [1, 2, 3]}\n{\"mag\": [4, 5, 6], \"t\": 1}\n"},
      {"many chunks", "long.csv", long_file(3 * kScanChunkSamples + 17), {"mx", "my", "mz"}},
      {"many chunks, gzip", "long.csv.gz", long_file(2 * kScanChunkSamples + 5)},
      {"exactly one chunk", "one.csv", long_file(kScanChunkSamples)},
  };
  const TempDir dir("magcal-scan");
  for (const ScanCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const fs::path path = dir.path() / c.name;
    if (path.extension() == ".gz") {
      write_gzip(path, c.text);
    } else {
      write_text(path, c.text);
    }
    const SampleFileOptions options{c.columns, c.skip_bad};
    const SampleFile read = read_sample_path(path.string(), options);
    const Scanned scanned = scan(path, options);
    const SampleFile& file = scanned.scan.file;

    EXPECT_EQ(read.sample_count, read.samples.size());
    EXPECT_TRUE(file.samples.empty());
    EXPECT_EQ(file.sample_count, read.samples.size());
    ASSERT_EQ(scanned.samples.size(), read.samples.size());
    for (std::size_t i = 0; i < read.samples.size(); ++i) {
      ASSERT_EQ(scanned.samples[i], read.samples[i]) << "sample " << i;
    }
    EXPECT_EQ(file.skipped_lines, read.skipped_lines);
    EXPECT_EQ(file.ignored_lines, read.ignored_lines);
    EXPECT_EQ(file.microtesla_samples, read.microtesla_samples);
    EXPECT_EQ(file.warnings, read.warnings);
    EXPECT_EQ(file.header, read.header);
    EXPECT_EQ(file.columns, read.columns);

    // Full chunks but the last, none empty, all from the same buffer.
    for (std::size_t k = 0; k < scanned.chunk_sizes.size(); ++k) {
      EXPECT_GT(scanned.chunk_sizes[k], 0u) << "chunk " << k;
      if (k + 1 < scanned.chunk_sizes.size()) {
        EXPECT_EQ(scanned.chunk_sizes[k], kScanChunkSamples) << "chunk " << k;
      }
      EXPECT_EQ(scanned.chunk_data[k], scanned.chunk_data[0]) << "chunk " << k;
    }
  }
}

// The counts above are checked against read_sample_path; these pin a few to the numbers, so that
// both cannot be wrong alike.
TEST(SampleScan, CountsSamplesSkippedAndIgnoredLines) {
  const TempDir dir("magcal-scan");
  const fs::path path = dir.path() / "mixed.txt";
  write_text(path, "Fs,50\nmx my mz\n1 2 3\n4 abc 6\n7 8 9\nCal1:1,2,3\n");
  const Scanned scanned = scan(path, SampleFileOptions{{}, true});
  EXPECT_EQ(scanned.scan.file.sample_count, 2u);
  EXPECT_EQ(scanned.scan.file.skipped_lines, 1u);
  EXPECT_EQ(scanned.scan.file.ignored_lines, 2u);
  EXPECT_EQ(scanned.chunk_sizes, std::vector<std::size_t>{2});
}

// The same message and line as read_sample_path's, for each way a file can be wrong.
TEST(SampleScan, ThrowsTheErrorsReadSamplePathThrows) {
  const TempDir dir("magcal-scan");
  const auto message_of =
      [](const auto& read) -> std::optional<std::pair<std::size_t, std::string>> {
    try {
      read();
    } catch (const SampleFileError& error) {
      return std::pair{error.line(), std::string(error.what())};
    }
    return std::nullopt;
  };
  struct ErrorCase {
    const char* legend;
    const char* name;
    std::string bytes;
    std::vector<std::string> columns;
  };
  const std::vector<ErrorCase> cases = {
      {"a junk field", "junk.txt", "1 2 3\n4 abc 6\n", {}},
      {"junk after a full chunk", "late.csv", long_file(kScanChunkSamples + 3) + "1,2,x,4\n", {}},
      {"an unknown column name", "names.csv", "mx,my,mz\n1,2,3\n", {"mx", "my", "bz"}},
      {"names without a header", "noheader.txt", "1 2 3\n", {"mx", "my", "mz"}},
      // A gzip header, then a deflate block of the reserved type 3: zlib's "invalid block type".
      {"corrupt gzip",
       "broken.csv.gz",
       std::string("\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\x03\xff\xff\xff\xff", 14),
       {}},
  };
  for (const ErrorCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const fs::path path = dir.path() / c.name;
    write_text(path, c.bytes);
    const SampleFileOptions options{c.columns, false};
    const auto read_error = message_of([&] { read_sample_path(path.string(), options); });
    const auto scan_error = message_of([&] { scan(path, options); });
    ASSERT_TRUE(read_error.has_value());
    EXPECT_EQ(scan_error, read_error);
  }
  const std::string missing = (dir.path() / "missing.txt").string();
  const auto scan_error = message_of([&] { scan(missing, {}); });
  ASSERT_TRUE(scan_error.has_value());
  EXPECT_EQ(scan_error, message_of([&] { read_sample_path(missing, {}); }));
  EXPECT_NE(scan_error->second.find("missing.txt"), std::string::npos) << scan_error->second;
}

TEST(SampleScan, LetsThroughWhatTheSinkThrowsAndStopsThere) {
  const TempDir dir("magcal-scan");
  const fs::path path = dir.path() / "long.csv";
  write_text(path, long_file(3 * kScanChunkSamples));
  std::size_t chunks = 0;
  EXPECT_THROW(scan_sample_path(path.string(), {},
                                [&](std::span<const Eigen::Vector3d>) {
                                  if (++chunks == 2) throw std::runtime_error("enough");
                                }),
               std::runtime_error);
  EXPECT_EQ(chunks, 2u);
}

// The identity a reader of several scans checks: the same while the file stays as it was, and
// another once it is appended to or replaced.
TEST(SampleScan, TheFilesIdentityStaysUntilTheFileChanges) {
  const TempDir dir("magcal-scan");
  for (const char* name : {"samples.txt", "samples.txt.gz"}) {
    SCOPED_TRACE(name);
    const fs::path path = dir.path() / name;
    const auto write = [&](const std::string& text) {
      if (path.extension() == ".gz") {
        write_gzip(path, text);
      } else {
        write_text(path, text);
      }
    };
    write("1 2 3\n4 5 6\n");
    const SampleScan first = scan(path, {}).scan;
    EXPECT_EQ(first.opened, first.finished);
    EXPECT_EQ(first.opened.size_bytes, fs::file_size(path));
    const SampleScan again = scan(path, {}).scan;
    EXPECT_EQ(again.opened, first.opened);
    EXPECT_EQ(again.finished, first.opened);

    write("1 2 3\n4 5 6\n7 8 9\n");  // rewritten in place: another size and time
    EXPECT_NE(scan(path, {}).scan.opened, first.opened);

    const fs::path other = dir.path() / (std::string("other-") + name);
    fs::copy_file(path, other);
    const SampleScan before = scan(path, {}).scan;
    fs::rename(other, path);  // another file at the path: another inode
    EXPECT_NE(scan(path, {}).scan.opened.inode, before.opened.inode);
  }
}

}  // namespace
}  // namespace magcal::input
