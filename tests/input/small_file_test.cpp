// The small-file reader's results, one row a thing a path may name and what the reader must
// make of it: read, missing, not a regular file, too large, or an error with its errno.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "magcal/input/small_file.hpp"
#include "path_kinds.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

namespace magcal::input {
namespace {

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::write_text;

struct KindCase {
  const char* legend;
  std::string path;
  std::optional<std::size_t> max_bytes;
  SmallFileStatus status;
  int error_number;     // 0: none expected
  const char* message;  // a part of the message ("" when read)
};

TEST(SmallFile, TellsEachKindOfPathApart) {
  TempDir dir("magcal-small-file");
  const PathKinds kinds(dir.path());
  const fs::path &file = kinds.file, &link = kinds.link, &fifo = kinds.fifo, &loop = kinds.loop;
  const std::vector<KindCase> cases = {
      {"a regular file, no bound", file, std::nullopt, SmallFileStatus::read, 0, ""},
      {"a regular file at its bound", file, 12, SmallFileStatus::read, 0, ""},
      {"a symlink to one (followed)", link, 12, SmallFileStatus::read, 0, ""},
      {"one byte over the bound", file, 11, SmallFileStatus::too_large, 0, "larger than 11 bytes"},
      {"missing", dir.path() / "absent", 100, SmallFileStatus::missing, ENOENT, "cannot open"},
      {"below a file", file / "below", 100, SmallFileStatus::missing, ENOTDIR, "cannot open"},
      {"a directory", dir.path(), 100, SmallFileStatus::not_regular, 0, "(a directory)"},
      {"a FIFO (open does not block)", fifo, 100, SmallFileStatus::not_regular, 0, "(a FIFO)"},
      {"a device", "/dev/null", std::nullopt, SmallFileStatus::not_regular, 0,
       "(a character device)"},
      {"a symlink loop", loop, 100, SmallFileStatus::not_regular, ELOOP, "cannot open"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.legend);
    const SmallFileRead read = read_file(c.path, c.max_bytes);
    EXPECT_EQ(read.status, c.status) << read.message;
    EXPECT_EQ(read.error_number, c.error_number) << read.message;
    EXPECT_EQ(read.ok(), c.status == SmallFileStatus::read);
    if (read.ok()) {
      EXPECT_EQ(read.text, "twelve bytes");
      EXPECT_TRUE(S_ISREG(read.mode));
      EXPECT_EQ(read.message, "");
    } else {
      EXPECT_NE(read.message.find(c.message), std::string::npos) << read.message;
      EXPECT_NE(read.message.find(c.path), std::string::npos) << read.message;
      EXPECT_EQ(read.text, "");
    }
  }
}

// A permission is an error with its errno, not a missing file: only an unprivileged user gets
// EACCES (root reads a 0000 file), so this runs only when not root; the unprivileged ctest of
// tests/faults covers the daemon's side of it as nobody.
TEST(SmallFile, AnUnreadableFileIsAnErrorWithItsErrno) {
  ASSERT_NE(::geteuid(), 0U) << "root reads a mode 0000 file: ctest runs this as nobody";
  TempDir dir("magcal-small-file");
  const fs::path file = dir.path() / "secret";
  write_text(file, "x");
  fs::permissions(file, fs::perms::none);
  const SmallFileRead read = read_file(file, 100);
  EXPECT_EQ(read.status, SmallFileStatus::error);
  EXPECT_EQ(read.error_number, EACCES);
  EXPECT_NE(read.message.find("Permission denied"), std::string::npos) << read.message;
}

TEST(SmallFile, TheThrowingFormStopsOnAnythingButARead) {
  TempDir dir("magcal-small-file");
  const fs::path file = dir.path() / "file.txt";
  write_text(file, "abc");
  EXPECT_EQ(read_small_file(file, 3).text, "abc");
  EXPECT_THROW(read_small_file(file, 2), SmallFileError);
  EXPECT_THROW(read_small_file(dir.path() / "absent", 100), SmallFileError);
  EXPECT_THROW(read_small_file(dir.path(), 100), SmallFileError);
}

}  // namespace
}  // namespace magcal::input
