#include "log.hpp"

#include <unistd.h>

#include <atomic>

namespace magcal::daemon::log {

namespace {
std::atomic<int> g_level{static_cast<int>(LogLevel::info)};

void append_hex(std::string& out, unsigned char byte) {
  static constexpr char kDigits[] = "0123456789abcdef";
  out += "\\x";
  out += kDigits[byte >> 4];
  out += kDigits[byte & 0x0f];
}

// Length of the well-formed UTF-8 sequence at text[i] (a non-control code point), or 0.
std::size_t utf8_length(const std::string& text, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(text[k]); };
  const unsigned char lead = byte(i);
  std::size_t length = 0;
  char32_t code = 0;
  if (lead >= 0xc2 && lead <= 0xdf) {
    length = 2;
    code = lead & 0x1fu;
  } else if (lead >= 0xe0 && lead <= 0xef) {
    length = 3;
    code = lead & 0x0fu;
  } else if (lead >= 0xf0 && lead <= 0xf4) {
    length = 4;
    code = lead & 0x07u;
  } else {
    return 0;
  }
  if (i + length > text.size()) return 0;
  for (std::size_t k = 1; k < length; ++k) {
    if ((byte(i + k) & 0xc0) != 0x80) return 0;
    code = (code << 6) | (byte(i + k) & 0x3fu);
  }
  const char32_t smallest[] = {0, 0, 0x80, 0x800, 0x10000};
  if (code < smallest[length] || code > 0x10ffff || (code >= 0xd800 && code <= 0xdfff)) return 0;
  if (code >= 0x80 && code <= 0x9f) return 0;  // C1 controls (CSI is U+009B)
  return length;
}

}  // namespace

std::string escape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const auto byte = static_cast<unsigned char>(text[i]);
    if (byte >= 0x20 && byte < 0x7f) {
      if (byte == '\\') out += '\\';  // so an escape in the log always means an escaped byte
      out += static_cast<char>(byte);
      ++i;
    } else if (byte == '\n') {
      out += "\\n";
      ++i;
    } else if (byte == '\t') {
      out += "\\t";
      ++i;
    } else if (byte == '\r') {
      out += "\\r";
      ++i;
    } else if (const std::size_t length = byte >= 0x80 ? utf8_length(text, i) : 0; length > 0) {
      out.append(text, i, length);  // a label may well be UTF-8 text
      i += length;
    } else {
      append_hex(out, byte);
      ++i;
    }
  }
  return out;
}

void set_level(LogLevel level) {
  g_level = static_cast<int>(level);
}

void write(LogLevel level, const std::string& message) {
  if (static_cast<int>(level) > g_level) return;
  // Messages carry labels, paths and request data from outside: escaped, a message is one line
  // and cannot forge a "<N>" priority of its own or send terminal escapes.
  // One write() per line: lines from different threads never interleave.
  std::string line = "<" + std::to_string(static_cast<int>(level)) + ">" + escape(message) + "\n";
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
