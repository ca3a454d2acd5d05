#include "stdin_stream.hpp"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <streambuf>
#include <system_error>

namespace magcal::programs {
namespace {

// One read(2) of at most `room` bytes, retried when a signal interrupts it; 0 at end of input.
std::size_t read_some(char* into, std::size_t room) {
  for (;;) {
    const ssize_t got = ::read(STDIN_FILENO, into, room);
    if (got >= 0) return static_cast<std::size_t>(got);
    if (errno != EINTR) throw std::system_error(errno, std::generic_category(), "read stdin");
  }
}

class StdinBuffer final : public std::streambuf {
 protected:
  int_type underflow() override {
    if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
    const std::size_t got = read_some(buffer_.data(), buffer_.size());
    setg(buffer_.data(), buffer_.data(), buffer_.data() + got);
    return got == 0 ? traits_type::eof() : traits_type::to_int_type(buffer_[0]);
  }

  // The reader asks for its whole buffer at a time: what underflow left is copied, the rest is
  // read straight into the caller's memory until it is full or the input ends.
  std::streamsize xsgetn(char* into, std::streamsize count) override {
    const std::streamsize buffered = std::min<std::streamsize>(count, egptr() - gptr());
    if (buffered > 0) {
      std::memcpy(into, gptr(), static_cast<std::size_t>(buffered));
      gbump(static_cast<int>(buffered));
    }
    std::streamsize done = buffered;
    while (done < count) {
      const std::size_t got = read_some(into + done, static_cast<std::size_t>(count - done));
      if (got == 0) break;
      done += static_cast<std::streamsize>(got);
    }
    return done;
  }

 private:
  std::array<char, 4096> buffer_{};
};

}  // namespace

std::istream& stdin_stream() {
  static StdinBuffer buffer;
  static std::istream stream(&buffer);
  return stream;
}

}  // namespace magcal::programs
