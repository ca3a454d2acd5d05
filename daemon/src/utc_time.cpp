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
  const auto whole = floor<seconds>(time);
  const auto ms = duration_cast<milliseconds>(time - whole).count();
  char fraction[24];
  std::snprintf(fraction, sizeof fraction, ".%03lldZ", static_cast<long long>(ms));
  return format_utc(whole, "%Y-%m-%dT%H:%M:%S") + fraction;
}

std::optional<std::chrono::system_clock::time_point> parse_utc_iso8601(const std::string& text) {
  struct tm parts {};
  int year = 0, month = 0, day = 0, hour = 0, minute = 0, second = 0;
  char zulu = 0;
  int ms = 0;
  // To the millisecond: exactly three digits after the seconds.
  const bool to_ms = text.size() == 24 && text[19] == '.' &&
                     std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d.%3d%c", &year, &month, &day,
                                 &hour, &minute, &second, &ms, &zulu) == 8 &&
                     zulu == 'Z' && ms >= 0;
  const bool whole = !to_ms &&
                     std::sscanf(text.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%c", &year, &month, &day,
                                 &hour, &minute, &second, &zulu) == 7 &&
                     zulu == 'Z';
  if (!whole && !to_ms) return std::nullopt;
  parts.tm_year = year - 1900;
  parts.tm_mon = month - 1;
  parts.tm_mday = day;
  parts.tm_hour = hour;
  parts.tm_min = minute;
  parts.tm_sec = second;
  return std::chrono::system_clock::from_time_t(timegm(&parts)) + std::chrono::milliseconds(ms);
}

}  // namespace magcal::daemon
