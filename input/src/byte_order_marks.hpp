// The byte-order marks an editor may put at the start of a text file ("UTF-8 with BOM",
// Windows Notepad's "Unicode"): one table, read by the sample-file reader (line_stream.hpp:
// UTF-8's dropped, the others refused) and the token-file reader (every one refused). A mark
// added here is known to both. Internal to input/.
#pragma once

#include <cstddef>
#include <string_view>

namespace magcal::input::detail {

struct ByteOrderMark {
  std::string_view bytes;
  std::string_view name;      // as messages name it: "UTF-16 little-endian"
  std::string_view encoding;  // as iconv names it, byte order told by the mark: "UTF-16"
};

inline constexpr std::string_view kUtf8 = "UTF-8";

inline constexpr ByteOrderMark kByteOrderMarks[] = {
    {"\xEF\xBB\xBF", "UTF-8", kUtf8},
    {"\xFF\xFE", "UTF-16 little-endian", "UTF-16"},
    {"\xFE\xFF", "UTF-16 big-endian", "UTF-16"},
};

// The bytes a reader must have seen to tell whether a text starts with a mark.
inline constexpr std::size_t kLongestByteOrderMark = [] {
  std::size_t longest = 0;
  for (const ByteOrderMark& mark : kByteOrderMarks)
    longest = mark.bytes.size() > longest ? mark.bytes.size() : longest;
  return longest;
}();

// The mark `text` starts with, or null. The longest that matches, so a mark that begins with
// another (UTF-32 little-endian's FF FE 00 00 with UTF-16's FF FE) is told apart in any order.
inline const ByteOrderMark* find_byte_order_mark(std::string_view text) {
  const ByteOrderMark* found = nullptr;
  for (const ByteOrderMark& mark : kByteOrderMarks) {
    if (text.starts_with(mark.bytes) &&
        (found == nullptr || mark.bytes.size() > found->bytes.size()))
      found = &mark;
  }
  return found;
}

}  // namespace magcal::input::detail
