#include "log.hpp"

#include <unistd.h>

#include <atomic>

namespace magcal::daemon::log {

namespace {
std::atomic<int> g_level{static_cast<int>(LogLevel::info)};
}

void set_level(LogLevel level) {
  g_level = static_cast<int>(level);
}

void write(LogLevel level, const std::string& message) {
  if (static_cast<int>(level) > g_level) return;
  // One write() per line: lines from different threads never interleave.
  std::string line = "<" + std::to_string(static_cast<int>(level)) + ">" + message + "\n";
  const char* data = line.data();
  std::size_t left = line.size();
  while (left > 0) {
    const ssize_t n = ::write(STDERR_FILENO, data, left);
    if (n <= 0) return;  // stderr gone: nothing better to do than drop the line
    data += n;
    left -= static_cast<std::size_t>(n);
  }
}

}  // namespace magcal::daemon::log
