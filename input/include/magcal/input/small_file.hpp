// Reading a small file whole: a result or limits file of the command-line tools, magcald's
// config and token. Such a path may name anything: a FIFO would block open() without end, a
// device (/dev/zero) or a huge file would be read until memory runs out, a directory would read
// as empty. Only a regular file of at most `max_bytes` is read.
#pragma once

#include <sys/types.h>
#include <cstddef>
#include <stdexcept>
#include <string>

namespace magcal::input {

// Why a small file was not read, one line naming the path ("PATH: not a regular file (a FIFO)").
class SmallFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SmallFile {
  std::string text;
  mode_t mode = 0;  // st_mode of the file read (fstat of the descriptor, so no race)
};

// Opens `path` with O_NONBLOCK (a FIFO's open returns at once), follows symlinks, and reads it
// when it is a regular file of at most `max_bytes` (checked on the bytes read, so a file growing
// meanwhile is caught). Throws SmallFileError.
SmallFile read_small_file(const std::string& path, std::size_t max_bytes);

// The bounds of the callers: JSON results and limits of the tools, magcald's config file.
inline constexpr std::size_t kMaxJsonFileBytes = std::size_t{16} << 20;
inline constexpr std::size_t kMaxConfigFileBytes = std::size_t{1} << 20;

}  // namespace magcal::input
