// Lines into fields, and text of a file quoted for a message: the splitting every line form
// shares (data lines, headers, banners). Internal to input/.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace magcal::input::detail {

// Inline: both run on every line that goes the general way.
inline bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

inline std::string_view trim(std::string_view text) {
  while (!text.empty() && is_blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
  return text;
}

// True when `text` holds a control byte other than tab and CR (NUL, ESC, ...) or DEL: no line
// of text, most likely a binary bridge capture read as text.
inline bool holds_control_bytes(std::string_view text) {
  for (const char c : text) {
    const auto byte = static_cast<unsigned char>(c);
    if ((byte < 0x20 && c != '\t' && c != '\r') || byte == 0x7f) return true;
  }
  return false;
}

// Text from a file, quoted for a message: control bytes (NUL, ESC, ...) and DEL written as
// \xNN, so a message is neither cut at a NUL nor turned into a terminal escape sequence.
std::string in_quotes(std::string_view text);

// The names, each in_quotes, between ", ".
std::string list_names(const std::vector<std::string>& names);

// Splits a line into fields. A separator is a run of blanks holding at most one comma, so
// "1, 2, 3", "1 2 3" and "1,2,3" all have three fields while "1,,3" has an empty second one.
// A field in double quotes is taken without them.
void split_fields(std::string_view line, std::vector<std::string_view>& fields);

// A header's names, split on its separator only: one with ',' (or `separator` ';', or a tab)
// between its names keeps the blanks inside them ("Acc X", "MagX (uT)", "time stamp"); one
// with none is split on blanks. Names are trimmed and taken out of their double quotes.
std::vector<std::string> header_names(std::string_view line, char separator);

}  // namespace magcal::input::detail
