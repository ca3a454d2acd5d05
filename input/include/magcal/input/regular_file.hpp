// Opening a path that must name a regular file, the one way the small-file reader and magcald's
// samples reader open what they read. Such a path may name anything: a FIFO would block open()
// without end, a device or a directory is no file to read. The checks are made on the
// descriptor (fstat), so what is checked is what is read. Callers word their own messages from
// the reason.
#pragma once

#include <sys/stat.h>
#include <string>

namespace magcal::input {

// An owned file descriptor: closed when it goes out of scope unless released.
class FileDescriptor {
 public:
  FileDescriptor() = default;
  explicit FileDescriptor(int fd) : fd_(fd) {}
  ~FileDescriptor();
  FileDescriptor(FileDescriptor&& other) noexcept : fd_(other.release()) {}
  FileDescriptor& operator=(FileDescriptor&& other) noexcept;
  FileDescriptor(const FileDescriptor&) = delete;
  FileDescriptor& operator=(const FileDescriptor&) = delete;

  int get() const { return fd_; }
  bool valid() const { return fd_ >= 0; }
  // Gives the descriptor to the caller, who closes it.
  int release();

 private:
  int fd_ = -1;
};

enum class OpenStatus {
  opened,       // `fd` is open on a regular file; `info` is its fstat
  missing,      // no such file (ENOENT, or ENOTDIR: a component is not a directory)
  not_regular,  // a directory, FIFO, device, socket (`info` says which), or a symlink loop (ELOOP)
  error,        // there, but open() or fstat() failed: `error_number` says why (EACCES, EIO)
};

struct OpenedFile {
  OpenStatus status = OpenStatus::error;
  FileDescriptor fd;
  struct stat info {};       // the descriptor's fstat; zero when open() failed
  int error_number = 0;      // errno of missing and error, ELOOP of a loop
  bool stat_failed = false;  // the error was fstat's, the file opened
  bool symlink = false;      // not_regular: a symlink, refused (Links::refuse)
  bool ok() const { return status == OpenStatus::opened; }
};

// Whether the path's last component may be a symlink. magcald's state dir refuses one on reads
// as its writes do (a planted link would serve another file as a session's).
enum class Links { follow, refuse };

// Opens `path` read-only with O_NONBLOCK (a FIFO's open returns at once; a regular file reads
// as usual), O_NOCTTY and O_CLOEXEC, following symlinks unless `links` refuses them (then
// O_NOFOLLOW: a symlink is not_regular with `symlink` set), and keeps the descriptor only when
// it is a regular file. Never throws.
OpenedFile open_regular_file(const std::string& path, Links links = Links::follow);

}  // namespace magcal::input
