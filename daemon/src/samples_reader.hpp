// samples.csv read a block at a time: one line judged per call, so reading a file of millions
// of samples holds one block (64 KiB), whatever its length. read_samples_csv collects its samples
// with it; GET /sessions/{id}/samples checks an older session's file with it, noting where its
// rows lie, then sends those bytes of the same open file as they are (read_at), unparsed.
#pragma once

#include <sys/stat.h>

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "magcal/units.hpp"

namespace magcal::daemon::storage {

class SamplesReader {
 public:
  // What the next line of the file is.
  enum class Line {
    header,  // the first line naming the columns ("x,y,z" or "x_uT,y_uT,z_uT")
    sample,  // three finite numbers: `sample` holds them
    bad,     // a complete line that is neither (the file is damaged)
    torn,    // bytes after the last newline (the last write was cut off); the end follows
    end,     // nothing more
    error,   // read() failed: error() says why
  };

  // Opens `path` with input::open_regular_file, as read_state_file does: O_NONBLOCK, so a FIFO
  // planted there cannot block the open, O_NOFOLLOW, so a symlink is refused (not_a_file(),
  // "refusing to follow the symlink PATH"), and only a regular file is read. is_open() false:
  // exists(), not_a_file(), error().
  explicit SamplesReader(const std::filesystem::path& path);
  ~SamplesReader();
  SamplesReader(const SamplesReader&) = delete;
  SamplesReader& operator=(const SamplesReader&) = delete;

  bool is_open() const { return fd_ >= 0; }
  bool exists() const { return exists_; }          // false: there is no such file (no error)
  bool not_a_file() const { return not_a_file_; }  // with error(): a directory, FIFO, device
  const std::optional<std::string>& error() const { return error_; }  // "cannot read PATH: why"

  Line next(Eigen::Vector3d& sample);
  // The unit the header line named for its columns, once next() returned it; nullopt for
  // "x,y,z" or before.
  std::optional<Unit> header_unit() const { return header_unit_; }
  // Bytes of the file up to the end of the last complete line next() returned.
  std::size_t complete_bytes() const { return complete_bytes_; }
  // Where that line begins in the file.
  std::size_t line_begin() const { return line_begin_; }
  // The file's size when it was opened (0 when it is not open).
  std::size_t size_at_open() const { return static_cast<std::size_t>(opened_.st_size); }
  // Appends the file's bytes [offset, offset + size) to `out` (pread: where next() reads is
  // untouched). False when the file now ends before them (cut) or a read fails (error()).
  bool read_at(std::size_t offset, std::size_t size, std::string& out);
  // Back to the first line of the same open file, for a second pass: a file renamed over the
  // path since is not read, a file cut or rewritten in place is.
  bool rewind();
  // Why the open file is not as it was when opened (its size, mtime or ctime differ: written in
  // place, even to the same length, or its mode changed); nullopt when it is. Checked before a
  // reply read from it ends, so rows of two versions never pass for one file.
  std::optional<std::string> changed() const;

 private:
  // Reads more of the file behind what is held; false at the end or on an error.
  bool fill();

  std::filesystem::path path_;
  int fd_ = -1;
  bool exists_ = true;
  bool not_a_file_ = false;
  std::optional<std::string> error_;
  std::vector<char> block_;  // [begin_, end_) read and not yet judged
  std::size_t begin_ = 0;
  std::size_t end_ = 0;
  bool at_eof_ = false;
  bool first_line_ = true;
  std::optional<Unit> header_unit_;
  std::size_t complete_bytes_ = 0;
  std::size_t line_begin_ = 0;
  struct stat opened_ {};  // fstat() at the open
};

}  // namespace magcal::daemon::storage
