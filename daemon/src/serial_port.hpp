// Opening a USB-serial bridge (or a pty slave) the way a daemon should: non-blocking, raw,
// every termios option set explicitly, and exclusively (TIOCEXCL + flock) so two daemons
// cannot share one bridge.
#pragma once

#include <stdexcept>
#include <string>

namespace magcal::daemon {

class SerialOpenError : public std::runtime_error {
 public:
  enum class Kind {
    absent,  // the path does not exist (yet): unplugged, keep waiting
    busy,    // another process holds the lock
    // It is there and can never be a serial port: a regular file, a directory, a FIFO, a socket,
    // a block device, or a character device that is no tty (/dev/null).
    not_a_port,
    other,  // permissions, a tty that fails its setup, bad speed, ...
  };
  SerialOpenError(Kind kind, const std::string& message)
      : std::runtime_error(message), kind_(kind) {}
  Kind kind() const { return kind_; }

 private:
  Kind kind_;
};

// Opens `path` at `baud` (one of the rates Options accepts), 8N1, no flow control, raw, and
// flushes both queues. Returns the non-blocking descriptor; throws SerialOpenError. What the
// path is, after symlinks, is looked at before it is opened: a FIFO or a file is never opened.
int open_serial_port(const std::string& path, int baud);

// Clears TIOCEXCL and closes. The exclusive flag belongs to the tty, not to our descriptor: left
// set, it outlives us on any tty whose other side stays (a pty master, a USB bridge's driver
// state) and every later open by a non-root user fails with EBUSY. Errors are ignored (a pulled
// bridge is already gone).
void close_serial_port(int fd);

}  // namespace magcal::daemon
