// Reading a small file whole: a result or limits file of the command-line tools, magcald's
// config and token, and its state files. Such a path may name anything: a FIFO would block
// open() without end, a device (/dev/zero) or a huge file would be read until memory runs out,
// a directory would read as empty. Only a regular file is read, within a bound when one is set.
#pragma once

#include "magcal/input/regular_file.hpp"

#include <sys/types.h>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>

namespace magcal::input {

// What became of a read, so a caller can tell a file that is not there (nothing to load) from
// damage (not a file, too large) and from a file it may not read (a permission, an I/O error).
enum class SmallFileStatus {
  read,         // `text` holds the whole file
  missing,      // no such file (ENOENT, or ENOTDIR: a component is not a directory)
  not_regular,  // a directory, FIFO, device, socket, or a symlink loop (ELOOP)
  too_large,    // larger than the bound, at fstat or while reading (it grew)
  error,        // there, but could not be opened or read: `error_number` says why (EACCES, EIO)
};

struct SmallFileRead {
  SmallFileStatus status = SmallFileStatus::error;
  std::string text;      // the content, when read
  mode_t mode = 0;       // st_mode of the file (fstat of the descriptor, so no race); 0 unopened
  int error_number = 0;  // errno of missing and error, ELOOP of a loop
  std::string message;   // one line naming the path ("PATH: not a regular file (a FIFO)"), or ""
  bool symlink = false;  // not_regular: a symlink that `links` refused
  bool ok() const { return status == SmallFileStatus::read; }
};

// Opens `path` with O_NONBLOCK (a FIFO's open returns at once), follows symlinks unless `links`
// refuses them, and reads it when it is a regular file of at most `max_bytes` (none: any size;
// checked on the bytes read, so a file growing meanwhile is caught). Never throws for the
// file's sake.
SmallFileRead read_file(const std::string& path, std::optional<std::size_t> max_bytes,
                        Links links = Links::follow);

// Why a small file was not read: SmallFileRead::message.
class SmallFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct SmallFile {
  std::string text;
  mode_t mode = 0;  // st_mode of the file read
};

// read_file with a bound, for callers that stop on any failure: throws SmallFileError.
SmallFile read_small_file(const std::string& path, std::size_t max_bytes);

// read_small_file for a text file of settings (--accept limits, magcald's config): its text
// without the UTF-8 byte-order mark an editor saving "UTF-8 with BOM" writes and does not show,
// dropped as the sample reader drops it (else the first key reads as "\ufeffcoverage_min");
// throws SmallFileError for another mark (UTF-16: not UTF-8 text).
SmallFile read_small_text_file(const std::string& path, std::size_t max_bytes);

// The bounds of the callers: JSON results and limits of the tools, magcald's config file.
inline constexpr std::size_t kMaxJsonFileBytes = std::size_t{16} << 20;
inline constexpr std::size_t kMaxConfigFileBytes = std::size_t{1} << 20;

}  // namespace magcal::input
