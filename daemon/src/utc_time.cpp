#include "utc_time.hpp"

#include <ctime>

namespace magcal::daemon {

std::string format_utc(std::chrono::system_clock::time_point time, const char* pattern) {
  const std::time_t seconds = std::chrono::system_clock::to_time_t(time);
  struct tm parts {};
  gmtime_r(&seconds, &parts);
  char text[64];
  // The pattern is checked at each call site (the format attribute in the header).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
  const std::size_t length = std::strftime(text, sizeof text, pattern, &parts);
#pragma GCC diagnostic pop
  return std::string(text, length);
}

}  // namespace magcal::daemon
