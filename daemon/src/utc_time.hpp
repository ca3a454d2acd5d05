// Wall-clock times as text, always in UTC so that ids, file names and JSON do not depend on
// the rig's time zone.
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace magcal::daemon {

// `time` through strftime(3) with `pattern`, in UTC. The attribute has the compiler check each
// caller's pattern, as it would a direct strftime call.
std::string format_utc(std::chrono::system_clock::time_point time, const char* pattern)
    __attribute__((format(strftime, 2, 0)));

// "2026-12-12T08:30:00Z", for JSON.
inline std::string utc_iso8601(std::chrono::system_clock::time_point time) {
  return format_utc(time, "%Y-%m-%dT%H:%M:%SZ");
}
// "2026-12-12T08:30:00.125Z": the same form with the milliseconds (truncated), for a time judged
// to below a second (a self-test's `at`, whose age bounds its use; the times a rate is measured
// between).
std::string utc_iso8601_ms(std::chrono::system_clock::time_point time);
// The text of either read back ("...:00Z" or "...:00.125Z"); nullopt for anything else.
std::optional<std::chrono::system_clock::time_point> parse_utc_iso8601(const std::string& text);

}  // namespace magcal::daemon
