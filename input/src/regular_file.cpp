#include "magcal/input/regular_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <utility>

namespace magcal::input {

FileDescriptor::~FileDescriptor() {
  if (fd_ >= 0) ::close(fd_);
}

FileDescriptor& FileDescriptor::operator=(FileDescriptor&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = other.release();
  }
  return *this;
}

int FileDescriptor::release() {
  return std::exchange(fd_, -1);
}

OpenedFile open_regular_file(const std::string& path, Links links) {
  OpenedFile file;
  const int no_follow = links == Links::refuse ? O_NOFOLLOW : 0;
  FileDescriptor fd(::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC | no_follow));
  if (!fd.valid()) {
    file.error_number = errno;
    struct stat link {};
    file.symlink = no_follow != 0 && file.error_number == ELOOP &&
                   ::lstat(path.c_str(), &link) == 0 && S_ISLNK(link.st_mode);
    file.status = file.error_number == ENOENT || file.error_number == ENOTDIR ? OpenStatus::missing
                  : file.error_number == ELOOP ? OpenStatus::not_regular
                                               : OpenStatus::error;
    return file;
  }
  if (::fstat(fd.get(), &file.info) != 0) {
    file.error_number = errno;
    file.stat_failed = true;
    return file;
  }
  if (!S_ISREG(file.info.st_mode)) {
    file.status = OpenStatus::not_regular;
    return file;
  }
  file.fd = std::move(fd);
  file.status = OpenStatus::opened;
  return file;
}

}  // namespace magcal::input
