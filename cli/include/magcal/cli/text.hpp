// Text helpers for option values, shared by the parsers of flags, config files and the
// [acceptance] limits, so they agree on what counts as blank.
#pragma once

#include <string>

namespace magcal::cli {

// `text` without the spaces, tabs and carriage returns (a CRLF file's) around it.
inline std::string trim(const std::string& text) {
  const auto first = text.find_first_not_of(" \t\r");
  if (first == std::string::npos) return {};
  const auto last = text.find_last_not_of(" \t\r");
  return text.substr(first, last - first + 1);
}

}  // namespace magcal::cli
