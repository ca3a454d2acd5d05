// The reader's one buffer: lines cut out of a source's bytes and fed to the reader where they
// lie. Inline, so that each source's read loop holds the line loop and the reader's fast path.
// Internal to input/.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <memory>
#include <string>
#include <string_view>

#include "byte_order_marks.hpp"
#include "magcal/input/sample_file.hpp"
#include "plain_line.hpp"
#include "sample_reader.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

// Feeds a reader line by line from a source read into one buffer of a line of kMaxLineBytes and
// its newline: a line is handed on as a view into the buffer, an unfinished one moved to the
// front before the next read. Nothing grows with the input. `read_some(into, room)` returns the
// bytes it put there, 0 at the end, and throws SampleFileError on a read error.
class LineStream {
 public:
  explicit LineStream(SampleFileReader& reader)
      // kLineSlackBytes after the last byte a line can hold: parse_plain_line reads there.
      // Not zeroed as a whole (256 KiB, a memset and 64 page faults for a file of a few
      // lines): run() zeroes the slack after each read's bytes, the only unwritten bytes read.
      : reader_(reader), buffer_(new char[kBufferBytes + kLineSlackBytes]) {}

  template <typename ReadSome>
  void run(ReadSome&& read_some) {
    std::size_t held = 0;  // bytes of an unfinished line at the front of the buffer
    bool bom_checked = false;
    while (true) {
      const std::size_t got = read_some(buffer_.get() + held, kBufferBytes - held);
      std::memset(buffer_.get() + held + got, 0, kLineSlackBytes);
      const bool at_end = got == 0;
      std::string_view data(buffer_.get(), held + got);
      if (!bom_checked) {  // once a stream: its first bytes, never a line's
        if (data.size() < kFirstBytes && !at_end) {  // too little yet to tell
          held = data.size();
          continue;
        }
        bom_checked = true;
        // A UTF-8 byte order mark (spreadsheet CSV exports write one) would glue onto the
        // first name.
        data.remove_prefix(utf8_mark_or_refuse(data));
      }
      std::size_t start = 0;
      while (true) {
        const std::size_t end = data.find('\n', start);
        if (end == std::string_view::npos) break;
        line(data.substr(start, end - start));
        start = end + 1;
      }
      std::string_view rest = data.substr(start);
      if (at_end) {
        if (!rest.empty()) line(rest);
        return;
      }
      if (rest.size() > kMaxLineBytes) {  // no newline in a whole buffer
        too_long();
        rest = {};
      }
      // memmove's source may not be null even for 0 bytes, and an emptied view's is.
      if (!rest.empty()) std::memmove(buffer_.get(), rest.data(), rest.size());
      held = rest.size();
    }
  }

 private:
  void line(std::string_view text) {
    ++line_number_;
    if (discarding_) {  // the end of a line too long to hold, already counted
      discarding_ = false;
      return;
    }
    try {
      reader_.feed(text, line_number_);
    } catch (const SampleFileError& error) {
      throw with_binary_hint(error, text);
    }
  }

  // The error path only: a line of this error holding control bytes (NUL, ...) is most likely
  // a binary bridge capture given as text, whose "is not a number" says nothing of what to do.
  SampleFileError with_binary_hint(const SampleFileError& error, std::string_view text) const {
    if (error.line() != line_number_ || !holds_control_bytes(text)) return error;
    return SampleFileError(error.line(),
                           std::string(error.what()) +
                               "; the line holds bytes that are not text: this looks like a "
                               "binary capture of the bridge",
                           true);
  }

  // The bytes of the UTF-8 byte order mark `start` begins with (0 without one); text that is
  // not the reader's (UTF-8 or ASCII), told by its first bytes, is refused: read as lines, its
  // NULs or compressed bytes would be called a binary capture of the bridge, and the advice for
  // one leads nowhere.
  static std::size_t utf8_mark_or_refuse(std::string_view start) {
    const ByteOrderMark* mark = find_byte_order_mark(start);
    if (mark != nullptr && mark->encoding != kUtf8) {
      const std::string encoding(mark->encoding);
      throw SampleFileError(1, "line 1: the file is " + encoding + " text (it starts with a " +
                                   encoding + " byte order mark); save it as UTF-8 (iconv -f " +
                                   encoding + " -t UTF-8)");
    }
    if (start.starts_with(kGzipMagic)) {
      throw SampleFileError(1,
                            "line 1: the data is gzip-compressed (it starts with gzip's magic "
                            "bytes); give the file a name ending .gz, or decompress it first "
                            "(zcat)");
    }
    return mark == nullptr ? 0 : mark->bytes.size();
  }

  // A full buffer without a newline: malformed, or skipped up to its newline with skip_bad.
  void too_long() {
    if (discarding_) return;
    reader_.skip_or_throw(line_number_ + 1, "longer than " + std::to_string(kMaxLineBytes) +
                                                " bytes, not a sample line");
    discarding_ = true;
  }

  // gzip's magic bytes (RFC 1952, 2.3.1): not a byte order mark, so not in their table.
  static constexpr std::string_view kGzipMagic = "\x1F\x8B";
  // The first bytes of a stream that tell its encoding: the longest mark, or gzip's magic.
  static constexpr std::size_t kFirstBytes = std::max(kLongestByteOrderMark, kGzipMagic.size());

  // A longest line and its newline: a line of kMaxLineBytes is read, a longer one refused.
  static constexpr std::size_t kBufferBytes = kMaxLineBytes + 1;

  SampleFileReader& reader_;
  std::unique_ptr<char[]> buffer_;
  std::size_t line_number_ = 0;
  bool discarding_ = false;  // inside a line too long to hold
};

}  // namespace magcal::input::detail
