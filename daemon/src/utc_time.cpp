#include "utc_time.hpp"

#include <cstdio>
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

std::string utc_iso8601_ms(std::chrono::system_clock::time_point time) {
  using namespace std::chrono;
  const auto ms = floor<milliseconds>(time);
  const auto whole = floor<seconds>(ms);
  char fraction[8];
  std::snprintf(fraction, sizeof fraction, ".%03dZ", static_cast<int>((ms - whole).count()));
  return format_utc(whole, "%Y-%m-%dT%H:%M:%S") + fraction;
}

std::optional<std::chrono::system_clock::time_point> parse_utc_iso8601(const std::string& text) {
  struct tm parts {};
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0;
  int end = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%n", &year, &month, &day, &hour, &minute,
                  &second, &end) != 6)
    return std::nullopt;
  // The rest is "Z" (whole seconds, as files written before the milliseconds hold) or ".mmmZ".
  const std::string rest = text.substr(static_cast<std::size_t>(end));
  int millis = 0;
  if (rest.size() == 5 && rest[0] == '.' && rest[4] == 'Z') {
    for (std::size_t i = 1; i < 4; ++i) {
      if (rest[i] < '0' || rest[i] > '9') return std::nullopt;
      millis = millis * 10 + (rest[i] - '0');
    }
  } else if (rest != "Z") {
    return std::nullopt;
  }
  parts.tm_year = year - 1900;
  parts.tm_mon = month - 1;
  parts.tm_mday = day;
  parts.tm_hour = hour;
  parts.tm_min = minute;
  parts.tm_sec = second;
  return std::chrono::system_clock::from_time_t(timegm(&parts)) + std::chrono::milliseconds(millis);
}

}  // namespace magcal::daemon
