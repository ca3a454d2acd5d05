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
#include "gzip_stream.hpp"
#include "magcal/input/sample_file.hpp"
#include "plain_line.hpp"
#include "sample_reader.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

// Feeds a reader line by line from a source read into one buffer of a line of kMaxLineBytes and
// its newline (LF, CRLF or a bare CR): a line is handed on as a view into the buffer, an unfinished
// one moved to the front before the next read. Nothing grows with the input. `read_some(into,
// room)` returns the bytes it put there, 0 at the end, and throws SampleFileError on a read error.
class LineStream {
 public:
  explicit LineStream(SampleFileReader& reader)
      // kLineSlackBytes after the last byte a line can hold: parse_plain_line reads there.
      // Not zeroed as a whole (256 KiB, a memset and 64 page faults for a file of a few
      // lines): run() zeroes the slack after each read's bytes, the only unwritten bytes read.
      : reader_(reader), buffer_(new char[kBufferBytes + kLineSlackBytes]) {}

  template <typename ReadSome>
  void run(ReadSome&& read_some) {
    bool ended = false;
    const std::size_t first = read_first_bytes(read_some, ended);
    if (!std::string_view(buffer_.get(), first).starts_with(kGzipMagic)) {
      lines(read_some, first, ended);
      return;
    }
    // gzip data, whatever the name (or none: stdin): its first bytes are in the buffer. A size
    // to reserve for is the compressed one's, no measure of the samples.
    reader_.expect_bytes(0);
    GzipStream gzip(
        [&read_some, ended](char* into, std::size_t room) {
          return ended ? std::size_t{0} : read_some(into, room);
        },
        std::string_view(buffer_.get(), first));
    const auto inflated = [&gzip](char* into, std::size_t room) {
      return gzip.read_some(into, room);
    };
    bool inflated_ended = false;
    const std::size_t inner = read_first_bytes(inflated, inflated_ended);
    if (std::string_view(buffer_.get(), inner).starts_with(kGzipMagic)) {
      throw SampleFileError(1,
                            "line 1: the data is gzip-compressed twice (gzip data inside gzip "
                            "data); decompress it once first (gunzip)");
    }
    lines(inflated, inner, inflated_ended);
  }

 private:
  // Reads until the buffer holds the bytes that tell what the stream is (kFirstBytes), or the
  // stream ends (`ended`). Returns the bytes held.
  template <typename ReadSome>
  std::size_t read_first_bytes(ReadSome& read_some, bool& ended) {
    std::size_t held = 0;
    while (held < kFirstBytes) {
      const std::size_t got = read_some(buffer_.get() + held, room_after(held));
      if (got == 0) {
        ended = true;
        break;
      }
      held += got;
    }
    return held;
  }

  // The line loop over a stream of text whose first `held` bytes are in the buffer already.
  template <typename ReadSome>
  void lines(ReadSome& read_some, std::size_t held, bool ended) {
    bool first_bytes = true;
    while (true) {
      std::size_t got = 0;
      if (!first_bytes && !ended) got = read_some(buffer_.get() + held, room_after(held));
      const bool at_end = ended || (!first_bytes && got == 0);
      std::memset(buffer_.get() + held + got, 0, kLineSlackBytes);
      std::string_view data(buffer_.get(), held + got);
      if (first_bytes) {  // once a stream: its first bytes, never a line's
        first_bytes = false;
        // A UTF-8 byte order mark (spreadsheet CSV exports write one) would glue onto the
        // first name.
        data.remove_prefix(utf8_mark_or_refuse(data));
      }
      std::size_t start = 0;
      // The LF of a CRLF whose CR ended the last read's bytes.
      if (lf_may_follow_ && !data.empty() && data.front() == '\n') start = 1;
      lf_may_follow_ = false;
      // A line ends at LF, CRLF or a bare CR (old Mac tools, some serial terminals). Each found
      // by memchr over the buffer, the CR again only once passed: a file without CRs costs one
      // search a read, and its lines take the LF-only loop.
      std::size_t lf = data.find('\n', start);
      std::size_t cr = data.find('\r', start);
      while (true) {
        if (cr == std::string_view::npos) {  // no CR in the rest of these bytes
          for (; lf != std::string_view::npos; lf = data.find('\n', start)) {
            line(data.substr(start, lf - start));
            start = lf + 1;
          }
          break;
        }
        const std::size_t end = std::min(lf, cr);
        if (end == std::string_view::npos) break;
        line(data.substr(start, end - start));
        start = end + 1;
        if (end == cr) {
          if (start == data.size()) {  // its LF, if any, comes with the next read
            lf_may_follow_ = !at_end;
          } else if (data[start] == '\n') {
            ++start;
          }
          cr = data.find('\r', start);
        }
        if (lf < start) lf = data.find('\n', start);
      }
      std::string_view rest = data.substr(start);
      if (at_end) {
        if (!rest.empty()) line(rest, true);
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

  // `unterminated`: the input's last line, no line end after it.
  void line(std::string_view text, bool unterminated = false) {
    ++line_number_;
    if (discarding_) {  // the end of a line too long to hold, already counted
      discarding_ = false;
      return;
    }
    try {
      if (unterminated) {
        reader_.feed_unterminated(text, line_number_);
      } else {
        reader_.feed(text, line_number_);
      }
    } catch (const SampleFileError& error) {
      throw with_advice(error, text);
    }
  }

  // The error path only: a line of this error holding control bytes (NUL, ...) is most likely
  // a binary bridge capture given as text, whose "is not a number" says nothing of what to do;
  // any other bad line can be skipped.
  SampleFileError with_advice(const SampleFileError& error, std::string_view text) const {
    if (error.line() != line_number_) return error;
    if (holds_control_bytes(text)) {
      return SampleFileError(error.line(),
                             std::string(error.what()) +
                                 "; the line holds bytes that are not text: this looks like a "
                                 "binary capture of the bridge",
                             true, error.bad_line());
    }
    if (!error.bad_line()) return error;
    return SampleFileError(error.line(), std::string(error.what()) + std::string(kSkipBadAdvice),
                           false, true);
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
    return mark == nullptr ? 0 : mark->bytes.size();
  }

  // The bytes a read may put after `held`: kReadBytes, as far as the buffer goes. A file of
  // short lines so touches kReadBytes of the buffer and a little more, not all kBufferBytes:
  // the buffer fills further only under a line that long.
  static std::size_t room_after(std::size_t held) {
    return std::min(kBufferBytes - held, kReadBytes);
  }

  // A full buffer without a newline: malformed, or skipped up to its newline with skip_bad.
  void too_long() {
    if (discarding_) return;
    try {
      reader_.skip_or_throw(line_number_ + 1, "longer than " + std::to_string(kMaxLineBytes) +
                                                  " bytes, not a sample line");
    } catch (const SampleFileError& error) {
      throw SampleFileError(error.line(), error.what() + std::string(kSkipBadAdvice), false, true);
    }
    discarding_ = true;
  }

  // What every error of a bad line ends with, unless it looks like a binary capture.
  static constexpr std::string_view kSkipBadAdvice = " (--skip-bad skips such lines)";

  // gzip's magic bytes (RFC 1952, 2.3.1): not a byte order mark, so not in their table.
  static constexpr std::string_view kGzipMagic = "\x1F\x8B";
  // The first bytes of a stream that tell its encoding: the longest mark, or gzip's magic.
  static constexpr std::size_t kFirstBytes = std::max(kLongestByteOrderMark, kGzipMagic.size());

  // A longest line and its newline: a line of kMaxLineBytes is read, a longer one refused.
  static constexpr std::size_t kBufferBytes = kMaxLineBytes + 1;
  // What one read asks for beyond the bytes held.
  static constexpr std::size_t kReadBytes = std::size_t{64} << 10;

  SampleFileReader& reader_;
  std::unique_ptr<char[]> buffer_;
  std::size_t line_number_ = 0;
  bool discarding_ = false;     // inside a line too long to hold
  bool lf_may_follow_ = false;  // the last read's bytes ended with a CR
};

}  // namespace magcal::input::detail
