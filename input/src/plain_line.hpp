// The fast path: the common data line ("%.2f" fields) split and parsed in one scan, inlined into
// the reader's line loop. A line it does not fully understand goes the general way
// (sample_reader.cpp), which gives the same samples, errors and counts. Internal to input/.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string_view>

#include <Eigen/Core>

#include "numbers.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

// Bytes readable past the end of any line handed to the reader: parse_plain_line loads 8
// bytes at a time. LineStream's buffer has them.
inline constexpr std::size_t kLineSlackBytes = 8;

// The 8 bytes at p, the first in the lowest byte.
[[gnu::always_inline]] inline std::uint64_t load_8_bytes(const char* p) {
  std::uint64_t chunk = 0;
  std::memcpy(&chunk, p, sizeof chunk);
  if constexpr (std::endian::native == std::endian::big) chunk = __builtin_bswap64(chunk);
  return chunk;
}

// Each byte of `chunk` that is not '0'..'9' flagged by its top bit (below '0' wraps, above '9'
// reaches 0x80). The digits before the first such byte neither carry nor borrow, so that byte
// is flagged right; the flags after it may be wrong, and only the lowest is trusted.
[[gnu::always_inline]] inline std::uint64_t non_digit_flags(std::uint64_t chunk) {
  return ((chunk + 0x4646464646464646) | (chunk - 0x3030303030303030)) & 0x8080808080808080;
}

// The value of the `length` (1..8) decimal digits in the low bytes of `chunk` (the SWAR method
// of D. Lemire, "Number parsing at a gigabyte per second", 2021): no loop whose length varies
// from number to number, whose mispredicted exits cost more than the arithmetic.
[[gnu::always_inline]] inline std::uint64_t digits_value(std::uint64_t chunk, int length) {
  // The digits' values, moved up past (8 - length) zero bytes, read as "000ddddd".
  std::uint64_t v = (chunk - 0x3030303030303030) << (8 * (8 - length));
  v = (v * 10) + (v >> 8);  // each 16-bit lane: two digits
  return (((v & 0x000000FF000000FF) * (100 + (1000000ULL << 32))) +
          (((v >> 16) & 0x000000FF000000FF) * (1 + (10000ULL << 32)))) >>
         32;
}

// A run of decimal digits at p read in one 8-byte step. Reads p[0..8) (kLineSlackBytes past
// `end` at most) but takes no byte at or past `end`. length 8 means "8 or more": the caller
// leaves such a number to the general path.
struct DigitRun {
  std::uint64_t value = 0;
  int length = 0;
};

// Inlined: a call per number cost 9 % of a 1e6-line fit (perf).
[[gnu::always_inline]] inline DigitRun digit_run(const char* p, const char* end) {
  const std::uint64_t chunk = load_8_bytes(p);
  const std::uint64_t non_digit = non_digit_flags(chunk);
  const auto length = static_cast<int>(
      std::min<std::ptrdiff_t>(non_digit == 0 ? 8 : std::countr_zero(non_digit) / 8, end - p));
  DigitRun run;
  run.length = length;
  if (length == 0 || length == 8) return run;
  run.value = digits_value(chunk, length);
  return run;
}

// 10^n as integers, for a whole part moved past its fraction digits.
inline constexpr std::uint64_t kIntegerPowersOfTen[] = {1,     10,     100,     1000,
                                                        10000, 100000, 1000000, 10000000};

// Flags (the top bit of each byte) on the bytes of `chunk` outside `first`..'9', each byte
// tested on its own: its low 7 bits plus an offset below 0x80 carry into no other byte.
template <char kFirst>
[[gnu::always_inline]] inline std::uint64_t flags_outside(std::uint64_t chunk) {
  constexpr std::uint64_t kBytes = 0x0101010101010101;
  const std::uint64_t low7 = chunk & (0x7F * kBytes);
  const std::uint64_t from_first = low7 + (0x80 - kFirst) * kBytes;  // top bit: >= kFirst
  const std::uint64_t above_nine = low7 + (0x80 - ('9' + 1)) * kBytes;
  return (chunk | ~from_first | above_nine) & (0x80 * kBytes);
}

// A plain decimal [-]ddd[.ddd] at p < end (fewer than 8 digits each side of the point), read up
// to the first byte that is no part of it, which is left at p. The value is parse_short_decimal's,
// the exact integer of all its digits over an exact power of ten. False, p anywhere, for
// anything else (no digit, 8 digits or more on a side, "12.", "1.2.3"). Needs kLineSlackBytes
// readable past `end`, the first of them no digit nor '.' (LineStream: the '\n', or a zero).
[[gnu::always_inline]] inline bool plain_decimal(const char*& p, const char* end, double& value) {
  // The sign taken without a branch: signs alternate at random in a log, and a branch
  // mispredicted on one number in three cost 5 % of a 1e6-line fit (perf task-clock).
  const bool negative = *p == '-';
  p += negative ? 1 : 0;
  const std::uint64_t chunk = load_8_bytes(p);
  // Both found from the one load, neither waiting for the other: the first byte outside
  // '.'..'9' ends the number (the byte at `end` is one), the first non-digit is its point.
  const std::uint64_t outside = flags_outside<'.'>(chunk);
  const std::uint64_t non_digit = flags_outside<'0'>(chunk);  // holds every outside flag
  std::uint64_t whole = 0;
  int fraction_digits = 0;
  if (outside != 0) {
    const int length = std::countr_zero(outside) / 8;
    const int point = std::countr_zero(non_digit) / 8;
    if (point == 0) return false;
    if (point < length) {
      fraction_digits = length - point - 1;
      if (fraction_digits == 0 || static_cast<char>(chunk >> (8 * point)) != '.') return false;
      const std::uint64_t fraction_mask = (std::uint64_t{1} << (8 * fraction_digits)) - 1;
      if (((non_digit >> (8 * point + 8)) & fraction_mask) != 0) return false;  // a second '.'
      // The digits on both sides, the fraction moved down over the point: one run.
      const std::uint64_t below_point = (std::uint64_t{1} << (8 * point)) - 1;
      whole = digits_value((chunk & below_point) | ((chunk >> 8) & ~below_point), length - 1);
    } else {
      whole = digits_value(chunk, point);
    }
    p += length;
  } else {
    // 8 bytes of digits and points: a run of digits then perhaps a long fraction, each read
    // as its own run, or too long.
    const DigitRun integer = digit_run(p, end);
    if (integer.length == 0 || integer.length == 8) return false;
    p += integer.length;
    whole = integer.value;
    if (p != end && *p == '.') {
      ++p;
      const DigitRun fraction = digit_run(p, end);
      if (fraction.length == 0 || fraction.length == 8) return false;
      p += fraction.length;
      fraction_digits = fraction.length;
      // At most 7 + 7 digits: below parse_short_decimal's 15, an exact double.
      whole = whole * kIntegerPowersOfTen[fraction_digits] + fraction.value;
    }
  }
  const double magnitude =
      static_cast<double>(whole) / kPowersOfTen[static_cast<std::size_t>(fraction_digits)];
  // -magnitude, as the sign bit set on a magnitude >= +0 (the same bits, "-0.00" too).
  value = std::bit_cast<double>(std::bit_cast<std::uint64_t>(magnitude) |
                                (std::uint64_t{negative} << 63));
  return true;
}

// The common data line read in one scan: blanks, then fields that are plain decimals
// [-]ddd[.ddd] (fewer than 8 digits each side of the point) parsed as they are split (the
// separate splitter and parser each read every character: 14 % and 11 % of a 1e6-line `magcal
// fit` in perf). The value is parse_short_decimal's, an exact integer over an exact power of
// ten. Only the fields up to the last selected column are looked at, as the general path
// checks no others; the fields after them are only counted. Returns the line's field count, for
// the caller to compare with the file's first data line's, or 0, having changed nothing, on any
// line it does not fully understand (a comment, a tag, a timestamp, an empty or unusual field,
// exponents, '+', long numbers, separators of both kinds, "1,5 2"): that line goes the general
// way, so both give the same samples, errors and counts. Needs kLineSlackBytes readable past the
// line's end, the first of them no digit nor '.' (plain_decimal). kFirstThree: columns is {0, 1, 2}
// (the default), which needs no look-up per field.
template <bool kFirstThree>
std::size_t parse_plain_line(std::string_view line, const std::array<std::size_t, 3>& columns,
                             Eigen::Vector3d& sample) {
  const std::size_t last_column = kFirstThree ? 2 : std::max({columns[0], columns[1], columns[2]});
  const char* p = line.data();
  const char* const end = p + line.size();
  while (p != end && is_blank(*p)) ++p;
  // Not a comment, a JSON object or a tagged record ("Raw:"), which start otherwise.
  if (p == end || !(is_digit(*p) || *p == '-')) return 0;
  bool bare_comma = false;   // a separator that is one comma, no blank: "1,5"
  bool blanks_only = false;  // a separator without a comma: "1 5"
  for (std::size_t field = 0;; ++field) {
    const bool selected =
        kFirstThree || field == columns[0] || field == columns[1] || field == columns[2];
    if (selected) {
      double value = 0;
      if (!plain_decimal(p, end, value)) return 0;
      if (p != end && *p != ',' && !is_blank(*p)) return 0;
      if constexpr (kFirstThree) {
        sample[static_cast<Eigen::Index>(field)] = value;
      } else {
        for (std::size_t axis = 0; axis < 3; ++axis) {
          if (columns[axis] == field) sample[static_cast<Eigen::Index>(axis)] = value;
        }
      }
    } else {
      // An unselected field: any non-empty text, as split_fields takes it, but no ':' (a
      // serial-monitor timestamp, "12:01:02.345 ->", is dropped before the fields are split).
      const char* const begin = p;
      while (p != end && *p != ',' && !is_blank(*p)) {
        if (*p == ':') return 0;
        ++p;
      }
      if (p == begin) return 0;
    }
    if (field == last_column) {
      // The rest counted as split_fields splits it: blanks with at most one comma between
      // fields, and a trailing comma leaves an empty last field. A three-column line has no
      // rest: one test of p.
      std::size_t count = field + 1;
      while (true) {
        const char* const separator = p;
        while (p != end && is_blank(*p)) ++p;
        if (p == end) break;
        if (*p == ',') {
          ++p;
          while (p != end && is_blank(*p)) ++p;
          if (p == end) {
            ++count;
            break;
          }
          bare_comma |= p == separator + 1;
        } else {
          blanks_only = true;
        }
        ++count;
        while (p != end && *p != ',' && !is_blank(*p)) ++p;
      }
      // Both kinds of separator: perhaps decimal commas ("1,5 2,5 3,5"), which the general path
      // names even when the count is right.
      return bare_comma && blanks_only ? 0 : count;
    }
    // The separator: blanks, at most one comma, blanks; the next field must start after it.
    const char* const separator = p;
    while (p != end && is_blank(*p)) ++p;
    if (p != end && *p == ',') {
      ++p;
      while (p != end && is_blank(*p)) ++p;
      bare_comma |= p == separator + 1;
    } else {
      blanks_only = true;
    }
    if (p == end || *p == ',') return 0;
  }
}

}  // namespace magcal::input::detail
