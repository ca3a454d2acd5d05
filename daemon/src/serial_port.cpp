#include "serial_port.hpp"

#include <fcntl.h>
#include <grp.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

namespace magcal::daemon {

namespace {

speed_t speed_constant(int baud) {
  switch (baud) {
    case 1200:
      return B1200;
    case 2400:
      return B2400;
    case 4800:
      return B4800;
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 576000:
      return B576000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    default:
      return B0;
  }
}

std::string errno_text(int error_number) {
  return std::strerror(error_number);
}

// What a file of `mode` is when it can never be a tty; nullptr for a character device, which
// only opening it tells (a tty, or /dev/null).
const char* never_a_tty(mode_t mode) {
  if (S_ISREG(mode)) return "a regular file";
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISSOCK(mode)) return "a socket";
  if (S_ISBLK(mode)) return "a block device";
  return nullptr;
}

// `path`, and what it resolves to when a symlink leads elsewhere: the file named is the one
// found there, which a udev link hides.
std::string path_and_target(const std::string& path) {
  std::error_code error;
  const auto target = std::filesystem::canonical(path, error);
  if (error || target == std::filesystem::absolute(path, error).lexically_normal()) return path;
  return path + " (-> " + target.string() + ")";
}

std::string not_a_port(const std::string& path, const std::string& what) {
  return path_and_target(path) + " is " + what + ", not a serial port";
}

// What to do about an open the kernel refused, in the packaged unit's terms
// (systemd/magcald.service): EACCES is the device file's group and mode, EPERM the unit's device
// policy. `info` is the device's stat, null when that failed too.
std::string refusal_hint(int error, const struct stat* info) {
  if (error == EPERM)
    return " (under magcald.service: its DevicePolicy=closed allows ttyUSB and ttyACM devices "
           "only, by the drivers loaded when it started; for another tty add `DeviceAllow=char-"
           "<driver> rw` with `systemctl edit magcald`, for a driver loaded since, restart it)";
  if (error != EACCES) return "";
  std::string group = "dialout";
  if (info != nullptr) {
    struct group entry {};
    struct group* found = nullptr;
    char names[1024];
    if (getgrgid_r(info->st_gid, &entry, names, sizeof names, &found) == 0 && found != nullptr)
      group = found->gr_name;
    else
      group = std::to_string(info->st_gid);
    if ((info->st_mode & (S_IRGRP | S_IWGRP)) != (S_IRGRP | S_IWGRP))
      return " (its mode gives its group no read and write: a udev rule as "
             "systemd/99-magcal.rules sets GROUP=\"dialout\", MODE=\"0660\")";
  }
  return " (magcald's user needs the device's group " + group + ": `usermod -aG " + group +
         " USER` and log in again, or under systemd SupplementaryGroups=" + group +
         ", which magcald.service sets for dialout)";
}

}  // namespace

int open_serial_port(const std::string& path, int baud) {
  const speed_t speed = speed_constant(baud);
  if (speed == B0)
    throw SerialOpenError(SerialOpenError::Kind::other,
                          "unsupported baud rate " + std::to_string(baud));
  // stat follows symlinks, as open does. A path it cannot reach is left to open's error.
  struct stat info {};
  const bool stated = ::stat(path.c_str(), &info) == 0;
  if (stated) {
    if (const char* what = never_a_tty(info.st_mode))
      throw SerialOpenError(SerialOpenError::Kind::not_a_port, not_a_port(path, what));
  }
  // O_NOCTTY: a tty must never become our controlling terminal (a hangup would signal us).
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int error = errno;
    const auto kind =
        (error == ENOENT || error == ENODEV || error == ENXIO)
            ? SerialOpenError::Kind::absent
            : (error == EBUSY ? SerialOpenError::Kind::busy : SerialOpenError::Kind::other);
    throw SerialOpenError(kind,
                          "cannot open " + path + ": " + errno_text(error) +
                              (error == EBUSY ? " (in exclusive use by another process)" : "") +
                              refusal_hint(error, stated ? &info : nullptr));
  }
  auto fail = [&](SerialOpenError::Kind kind, const std::string& message) {
    ::close(fd);
    throw SerialOpenError(kind, message);
  };
  // flock first: TIOCEXCL does not stop root, the lock stops everyone who also takes it.
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    if (error == EWOULDBLOCK)
      fail(SerialOpenError::Kind::busy,
           path + " is in use by another process (it holds the lock; is another magcald running?)");
    fail(SerialOpenError::Kind::other, "cannot lock " + path + ": " + errno_text(error));
  }
  struct termios tio {};
  if (tcgetattr(fd, &tio) != 0) {
    const int error = errno;
    if (error == ENOTTY)
      fail(SerialOpenError::Kind::not_a_port,
           not_a_port(path, "a character device that is not a tty"));
    fail(SerialOpenError::Kind::other,
         "cannot read the tty settings of " + path + ": " + errno_text(error));
  }
  // Raw 8N1, no flow control, every flag spelled out rather than inherited from whoever used the
  // port last.
  tio.c_iflag &= ~static_cast<tcflag_t>(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL |
                                        IXON | IXOFF | IXANY | INPCK | IUCLC | IMAXBEL);
  tio.c_iflag |= IGNPAR;
  tio.c_oflag &= ~static_cast<tcflag_t>(OPOST);
  tio.c_lflag &= ~static_cast<tcflag_t>(ECHO | ECHONL | ECHOE | ECHOK | ICANON | ISIG | IEXTEN);
  tio.c_cflag &= ~static_cast<tcflag_t>(CSIZE | PARENB | PARODD | CSTOPB | CRTSCTS | HUPCL);
  tio.c_cflag |= CS8 | CLOCAL | CREAD;
  // VMIN=1, VTIME=0: with O_NONBLOCK a read returns what is there or fails with EAGAIN. (VMIN=0
  // would make an empty read return 0, which looks exactly like EOF to the reader.)
  tio.c_cc[VMIN] = 1;
  tio.c_cc[VTIME] = 0;
  if (cfsetispeed(&tio, speed) != 0 || cfsetospeed(&tio, speed) != 0)
    fail(SerialOpenError::Kind::other, "cannot set " + std::to_string(baud) + " baud on " + path);
  if (tcsetattr(fd, TCSANOW, &tio) != 0)
    fail(SerialOpenError::Kind::other, "cannot configure " + path + ": " + errno_text(errno));
  if (ioctl(fd, TIOCEXCL) != 0)
    fail(SerialOpenError::Kind::other, "cannot make " + path + " exclusive: " + errno_text(errno));
  // Whatever sat in the buffers came from before we owned the port.
  tcflush(fd, TCIOFLUSH);
  return fd;
}

void close_serial_port(int fd) {
  if (fd < 0) return;
  ::ioctl(fd, TIOCNXCL);
  ::close(fd);  // also drops the flock
}

}  // namespace magcal::daemon
