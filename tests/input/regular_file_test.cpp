// The regular-file opener both readers use: one row a thing a path may name, with the status,
// errno and descriptor the opener must give for it.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "magcal/input/regular_file.hpp"
#include "path_kinds.hpp"
#include "temp_dir.hpp"
#include "text_files.hpp"

namespace magcal::input {
namespace {

namespace fs = std::filesystem;
using magcal::testing::TempDir;
using magcal::testing::write_text;

bool is_open_fd(int fd) {
  return ::fcntl(fd, F_GETFD) != -1;
}

struct OpenCase {
  const char* legend;
  std::string path;
  OpenStatus status;
  int error_number;  // 0: none expected
  mode_t type;       // S_IFMT bits of `info`; 0 when open() failed
};

TEST(RegularFile, OpensOnlyARegularFileAndSaysWhyNot) {
  TempDir dir("magcal-regular-file");
  const PathKinds kinds(dir.path());
  const fs::path &file = kinds.file, &link = kinds.link, &fifo = kinds.fifo, &loop = kinds.loop;
  const std::vector<OpenCase> cases = {
      {"a regular file", file, OpenStatus::opened, 0, S_IFREG},
      {"a symlink to one (followed)", link, OpenStatus::opened, 0, S_IFREG},
      {"missing", dir.path() / "absent", OpenStatus::missing, ENOENT, 0},
      {"below a file", file / "below", OpenStatus::missing, ENOTDIR, 0},
      {"a directory", dir.path(), OpenStatus::not_regular, 0, S_IFDIR},
      {"a FIFO (open does not block)", fifo, OpenStatus::not_regular, 0, S_IFIFO},
      {"a device", "/dev/null", OpenStatus::not_regular, 0, S_IFCHR},
      {"a symlink loop", loop, OpenStatus::not_regular, ELOOP, 0},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.legend);
    OpenedFile opened = open_regular_file(c.path);
    EXPECT_EQ(opened.status, c.status);
    EXPECT_EQ(opened.ok(), c.status == OpenStatus::opened);
    EXPECT_EQ(opened.error_number, c.error_number);
    EXPECT_EQ(opened.info.st_mode & S_IFMT, c.type);
    EXPECT_FALSE(opened.stat_failed);
    EXPECT_EQ(opened.fd.valid(), opened.ok());
    if (opened.ok()) {
      EXPECT_EQ(opened.info.st_size, 12);
      char text[16] = {};
      EXPECT_EQ(::read(opened.fd.get(), text, sizeof text), 12);
      EXPECT_STREQ(text, "twelve bytes");
    }
  }
}

// The descriptor is the caller's: closed with the result, kept open once released.
TEST(RegularFile, TheDescriptorClosesWithItsOwnerUnlessReleased) {
  TempDir dir("magcal-regular-file");
  const fs::path file = dir.path() / "file.txt";
  write_text(file, "x");
  int fd = -1;
  {
    const OpenedFile opened = open_regular_file(file);
    ASSERT_TRUE(opened.ok());
    fd = opened.fd.get();
    EXPECT_TRUE(is_open_fd(fd));
  }
  EXPECT_FALSE(is_open_fd(fd));
  {
    OpenedFile opened = open_regular_file(file);
    ASSERT_TRUE(opened.ok());
    fd = opened.fd.release();
    EXPECT_FALSE(opened.fd.valid());
  }
  EXPECT_TRUE(is_open_fd(fd));
  FileDescriptor owner(fd);
  FileDescriptor moved = std::move(owner);
  EXPECT_FALSE(owner.valid());  // NOLINT(bugprone-use-after-move): what a move leaves
  EXPECT_EQ(moved.get(), fd);
}

// A permission is an error with its errno, not a missing file: only an unprivileged user gets
// EACCES, so this runs as nobody (its own ctest).
TEST(RegularFile, AnUnreadableFileIsAnErrorWithItsErrno) {
  ASSERT_NE(::geteuid(), 0U) << "root opens a mode 0000 file: ctest runs this as nobody";
  TempDir dir("magcal-regular-file");
  const fs::path file = dir.path() / "secret";
  write_text(file, "x");
  fs::permissions(file, fs::perms::none);
  const OpenedFile opened = open_regular_file(file);
  EXPECT_EQ(opened.status, OpenStatus::error);
  EXPECT_EQ(opened.error_number, EACCES);
  EXPECT_FALSE(opened.fd.valid());
}

}  // namespace
}  // namespace magcal::input
