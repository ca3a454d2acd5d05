// Logging to stderr with the "<N>" priority prefixes journald understands (sd-daemon(3)), so
// `journalctl -p warning -u magcald` works without libsystemd. Thread-safe; one line per call.
#pragma once

#include <string>

#include "options.hpp"

namespace magcal::daemon::log {

void set_level(LogLevel level);
// Writes one line at `level`; the message is escaped first (see escape()).
void write(LogLevel level, const std::string& message);
// The message as one safe line: newline, tab and CR as \n \t \r, a backslash doubled, other
// control bytes (C0, DEL, C1) and bytes that are not well-formed UTF-8 as \xHH.
std::string escape(const std::string& text);

inline void error(const std::string& message) {
  write(LogLevel::error, message);
}
inline void warning(const std::string& message) {
  write(LogLevel::warning, message);
}
inline void notice(const std::string& message) {
  write(LogLevel::notice, message);
}
inline void info(const std::string& message) {
  write(LogLevel::info, message);
}
inline void debug(const std::string& message) {
  write(LogLevel::debug, message);
}

}  // namespace magcal::daemon::log
