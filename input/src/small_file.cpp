#include "magcal/input/small_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

namespace magcal::input {

namespace {

const char* kind_of(mode_t mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a file";
}

std::string size_text(std::size_t bytes) {
  if (bytes >= (1u << 20) && bytes % (1u << 20) == 0) return std::to_string(bytes >> 20) + " MiB";
  return std::to_string(bytes) + " bytes";
}

}  // namespace

SmallFile read_small_file(const std::string& path, std::size_t max_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) throw SmallFileError("cannot open '" + path + "': " + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat info {};
  if (::fstat(fd, &info) != 0)
    throw SmallFileError("cannot read '" + path + "': " + std::strerror(errno));
  if (!S_ISREG(info.st_mode))
    throw SmallFileError(path + ": not a regular file (" + kind_of(info.st_mode) + ")");
  const std::string too_large =
      path + ": larger than " + size_text(max_bytes) + "; is it the right file?";
  if (static_cast<std::size_t>(info.st_size) > max_bytes) throw SmallFileError(too_large);
  SmallFile file;
  file.mode = info.st_mode;
  // One byte beyond the bound tells a file that grew past it since the fstat.
  file.text.resize(static_cast<std::size_t>(info.st_size) + 1);
  std::size_t used = 0;
  while (true) {
    if (used == file.text.size()) {
      if (used > max_bytes) throw SmallFileError(too_large);
      file.text.resize(std::min(max_bytes + 1, used * 2 + 4096));
    }
    const ssize_t got = ::read(fd, file.text.data() + used, file.text.size() - used);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) throw SmallFileError("cannot read '" + path + "': " + std::strerror(errno));
    if (got == 0) break;
    used += static_cast<std::size_t>(got);
  }
  if (used > max_bytes) throw SmallFileError(too_large);
  file.text.resize(used);
  return file;
}

}  // namespace magcal::input
