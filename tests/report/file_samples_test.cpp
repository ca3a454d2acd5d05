// FileSamples, the source of `magcal fit --low-memory`: every pass reads the file again and
// hands on the samples read_sample_path keeps; a file that is not the same between passes (or
// during one) is an input error, never other samples handed to the fit.
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "temp_dir.hpp"
#include "text_files.hpp"

#include "file_samples.hpp"
#include "input_error.hpp"
#include "magcal/input/sample_file.hpp"

namespace magcal::programs {
namespace {

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::write_gzip;
using magcal::testing::write_text;

void append_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::app);
  out << text;
}

// `count` sample lines.
std::string sample_rows(std::size_t count) {
  std::string text;
  for (std::size_t i = 0; i < count; ++i) {
    char line[64];
    std::snprintf(line, sizeof line, "%.2f,%zu,%.1f\n", 0.25 * static_cast<double>(i % 997),
                  i % 613, -0.5 * static_cast<double>(i % 89));
    text += line;
  }
  return text;
}

// The same under a header.
std::string sample_lines(std::size_t count) {
  return "mx,my,mz\n" + sample_rows(count);
}

constexpr std::size_t kManyChunks = 3 * input::kScanChunkSamples + 11;

// A pass's samples, and something to do on each chunk.
struct Collect final : fit::SamplePasses::Visitor {
  std::vector<Eigen::Vector3d> samples;
  std::function<void()> on_chunk = [] {};
  void chunk(std::span<const Eigen::Vector3d> run) override {
    samples.insert(samples.end(), run.begin(), run.end());
    on_chunk();
  }
};

// The message of the InputError pass() throws; "" when it throws none.
std::string pass_error(const FileSamples& source, Collect& visitor) {
  try {
    source.pass(visitor);
  } catch (const InputError& error) {
    return error.what();
  }
  return "";
}

// After drop(), every pass leaves out the samples it takes, over chunk boundaries, and size()
// counts the rest: what the fit is handed matches what it was told.
TEST(FileSamples, DroppedSamplesAreLeftOutOfEveryPass) {
  const TempDir dir("magcal-file-samples");
  const fs::path path = dir.path() / "samples.csv";
  write_text(path, sample_lines(kManyChunks));
  const input::SampleFile read = input::read_sample_path(path.string(), {});
  FileSamples source(path.string(), {});
  const auto drops = [](const Eigen::Vector3d& sample) { return sample.z() == 0; };
  std::vector<Eigen::Vector3d> kept = read.samples;
  std::erase_if(kept, drops);
  ASSERT_LT(kept.size(), read.samples.size());
  EXPECT_EQ(source.drop(drops), read.samples.size() - kept.size());
  EXPECT_EQ(source.size(), kept.size());
  for (int pass = 0; pass < 2; ++pass) {
    Collect visitor;
    source.pass(visitor);
    ASSERT_EQ(visitor.samples, kept) << "pass " << pass;
  }
}

TEST(FileSamples, EveryPassHandsOnTheSamplesReadSamplePathKeeps) {
  const TempDir dir("magcal-file-samples");
  const std::string text = sample_lines(kManyChunks) + "1,abc,3\n";  // one bad line, skipped
  const fs::path plain = dir.path() / "samples.csv";
  write_text(plain, text);
  const fs::path packed = dir.path() / "samples.csv.gz";
  write_gzip(packed, text);
  const input::SampleFileOptions options{{}, true};
  for (const fs::path& path : {plain, packed}) {
    SCOPED_TRACE(path.filename().string());
    const input::SampleFile read = input::read_sample_path(path.string(), options);
    ASSERT_EQ(read.samples.size(), kManyChunks);
    const FileSamples source(path.string(), options);
    EXPECT_EQ(source.size(), read.samples.size());
    EXPECT_EQ(source.in_memory(), nullptr);
    EXPECT_TRUE(source.file().samples.empty());
    EXPECT_EQ(source.file().skipped_lines, 1u);
    EXPECT_EQ(source.file().header, read.header);
    for (int pass = 0; pass < 3; ++pass) {
      Collect visitor;
      source.pass(visitor);
      ASSERT_EQ(visitor.samples, read.samples) << "pass " << pass;
    }
  }
}

TEST(FileSamples, APipeIsRefusedBeforeItIsRead) {
  const TempDir dir("magcal-file-samples");
  const fs::path fifo = dir.path() / "samples.fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  try {
    FileSamples source(fifo.string(), {});  // would block in open() were it read
    FAIL() << "a FIFO was taken";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("not a regular file"), std::string::npos)
        << error.what();
  }
}

TEST(FileSamples, TheFirstReadThrowsWhatReadSamplePathThrows) {
  const TempDir dir("magcal-file-samples");
  const fs::path path = dir.path() / "junk.txt";
  write_text(path, "1 2 3\n4 abc 6\n");
  EXPECT_THROW(FileSamples(path.string(), {}), input::SampleFileError);
  EXPECT_THROW(FileSamples((dir.path() / "missing.txt").string(), {}), input::SampleFileError);
}

// Each way a file can differ at the next pass, done after a first good pass.
TEST(FileSamples, AFileChangedBetweenPassesIsAnInputErrorNamingIt) {
  struct ChangeCase {
    const char* legend;
    std::function<void(const fs::path&)> change;
  };
  const std::vector<ChangeCase> cases = {
      {"appended to", [](const fs::path& p) { append_text(p, "7,8,9\n"); }},
      {"cut short", [](const fs::path& p) { write_text(p, sample_lines(kManyChunks - 1)); }},
      {"a line made bad", [](const fs::path& p) { append_text(p, "1,2,x\n"); }},
      {"replaced by a copy of itself",
       [](const fs::path& p) {
         const fs::path copy = p.string() + ".new";
         fs::copy_file(p, copy);
         fs::rename(copy, p);
       }},
      {"removed", [](const fs::path& p) { fs::remove(p); }},
  };
  const TempDir dir("magcal-file-samples");
  for (const ChangeCase& c : cases) {
    SCOPED_TRACE(c.legend);
    const fs::path path = dir.path() / "samples.csv";
    write_text(path, sample_lines(kManyChunks));
    const FileSamples source(path.string(), {});
    Collect first;
    ASSERT_EQ(pass_error(source, first), "");
    c.change(path);
    Collect second;
    const std::string error = pass_error(source, second);
    EXPECT_NE(error.find(path.string() + " changed while it was being fitted"), std::string::npos)
        << error;
  }
}

// What a pass that runs while the file is written to must not do: finish as if nothing happened,
// or hand the fit more samples than size().
TEST(FileSamples, AFileAppendedToDuringAPassIsAnInputError) {
  const TempDir dir("magcal-file-samples");
  const fs::path path = dir.path() / "samples.csv";
  write_text(path, sample_lines(kManyChunks));
  const FileSamples source(path.string(), {});
  Collect a_few;
  a_few.on_chunk = [&] {
    if (a_few.samples.size() == input::kScanChunkSamples) append_text(path, "7,8,9\n");
  };
  EXPECT_NE(pass_error(source, a_few).find("changed while it was being fitted"), std::string::npos);

  write_text(path, sample_lines(kManyChunks));
  const FileSamples again(path.string(), {});
  Collect many;
  many.on_chunk = [&] {
    if (many.samples.size() == input::kScanChunkSamples)
      append_text(path, sample_rows(kManyChunks));
  };
  EXPECT_NE(pass_error(again, many).find("more samples"), std::string::npos);
  EXPECT_LE(many.samples.size(), again.size());
}

TEST(FileSamples, WhatTheVisitorThrowsGoesThrough) {
  const TempDir dir("magcal-file-samples");
  const fs::path path = dir.path() / "samples.csv";
  write_text(path, sample_lines(kManyChunks));
  const FileSamples source(path.string(), {});
  Collect visitor;
  visitor.on_chunk = [] { throw std::runtime_error("stop"); };
  EXPECT_THROW(source.pass(visitor), std::runtime_error);
  Collect after;
  source.pass(after);
  EXPECT_EQ(after.samples.size(), kManyChunks);
}

}  // namespace
}  // namespace magcal::programs
