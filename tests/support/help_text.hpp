// --help text as a reader takes it: the words, whatever columns wrapped them.
#pragma once

#include <sstream>
#include <string>

namespace magcal::testing {

// `text` with every run of white space (line breaks and a continuation line's indent included)
// made one space, so a sentence is found wherever the help's columns or help2man broke it.
inline std::string words_of(const std::string& text) {
  std::istringstream in(text);
  std::string words;
  for (std::string word; in >> word;) words += (words.empty() ? "" : " ") + word;
  return words;
}

}  // namespace magcal::testing
