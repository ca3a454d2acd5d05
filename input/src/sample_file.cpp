// The sample-file reader of `magcal fit`: one sample per line, the rules are in sample_file.hpp.
// Bytes stream through one fixed buffer (LineStream); each line is parsed where it lies.
#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <fcntl.h>
#include <linux/mman.h>  // MADV_COLLAPSE, which glibc 2.36 does not name
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <nlohmann/json.hpp>

#include "magcal/input/sample_file.hpp"
#include "magcal/motioncal_format.hpp"
#include "magcal/protocol/decoder.hpp"

namespace magcal::input {
namespace {

bool is_blank(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

std::string_view trim(std::string_view text) {
  while (!text.empty() && is_blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
  return text;
}

// Text from a file, quoted for a message: control bytes (NUL, ESC, ...) and DEL written as
// \xNN, so a message is neither cut at a NUL nor turned into a terminal escape sequence.
std::string in_quotes(std::string_view text) {
  std::string out = "'";
  for (const char c : text) {
    const auto byte = static_cast<unsigned char>(c);
    if (byte < 0x20 || byte == 0x7f) {
      constexpr char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[byte >> 4];
      out += kHex[byte & 0xf];
    } else {
      out += c;
    }
  }
  return out + "'";
}

// A field written in double quotes (spreadsheet and pandas exports: "-0.0969686") without them.
std::string_view unquoted(std::string_view field) {
  if (field.size() >= 2 && field.front() == '"' && field.back() == '"')
    return field.substr(1, field.size() - 2);
  return field;
}

// The end of a field starting at `pos`: the next separator, or for a quoted field the end of
// its closing quote (so a quoted field may hold blanks and commas).
std::size_t field_end(std::string_view line, std::size_t pos) {
  if (line[pos] == '"') {
    const std::size_t close = line.find('"', pos + 1);
    if (close != std::string_view::npos) return close + 1;
  }
  std::size_t end = pos;
  while (end < line.size() && line[end] != ',' && !is_blank(line[end])) ++end;
  return end;
}

// Splits a line into fields. A separator is a run of blanks holding at most one comma, so
// "1, 2, 3", "1 2 3" and "1,2,3" all have three fields while "1,,3" has an empty second one.
// A field in double quotes is taken without them.
void split_fields(std::string_view line, std::vector<std::string_view>& fields) {
  fields.clear();
  line = trim(line);
  if (line.empty()) return;
  std::size_t pos = 0;
  while (true) {
    std::size_t end = field_end(line, pos);
    fields.push_back(unquoted(line.substr(pos, end - pos)));
    if (end == line.size()) return;
    // Consume the separator: blanks, then at most one comma, then blanks.
    while (end < line.size() && is_blank(line[end])) ++end;
    if (end < line.size() && line[end] == ',') {
      ++end;
      while (end < line.size() && is_blank(line[end])) ++end;
      if (end == line.size()) {  // a trailing comma leaves an empty last field
        fields.push_back(line.substr(end, 0));
        return;
      }
    }
    pos = end;
  }
}

// A header's names, split on its separator only: one with ',' (or `separator` ';', or a tab)
// between its names keeps the blanks inside them ("Acc X", "MagX (uT)", "time stamp"); one
// with none is split on blanks. Names are trimmed and taken out of their double quotes.
std::vector<std::string> header_names(std::string_view line, char separator) {
  line = trim(line);
  if (separator != ';') {
    if (line.find(',') != std::string_view::npos) {
      separator = ',';
    } else if (line.find('\t') != std::string_view::npos) {
      separator = '\t';
    } else {
      std::vector<std::string_view> fields;
      split_fields(line, fields);
      return {fields.begin(), fields.end()};
    }
  }
  std::vector<std::string> names;
  std::size_t pos = 0;
  bool quoted = false;
  for (std::size_t i = 0; i <= line.size(); ++i) {
    if (i < line.size() && line[i] == '"') quoted = !quoted;
    if (i == line.size() || (line[i] == separator && !quoted)) {
      names.emplace_back(unquoted(trim(line.substr(pos, i - pos))));
      pos = i + 1;
    }
  }
  return names;
}

enum class NumberKind {
  finite,        // a number we can use
  non_finite,    // NaN or Inf spelled out
  out_of_range,  // a number too large for a double, e.g. 1e999
  not_a_number,  // anything else (including empty)
};

// 10^f for the f fraction digits of a short decimal (parse_short_decimal, parse_plain_line).
constexpr double kPowersOfTen[] = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                   1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};

bool is_digit(char c) {
  return c >= '0' && c <= '9';
}

// Clinger's fast path (W. D. Clinger, "How to read floating point numbers accurately", PLDI
// 1990): a plain decimal [-]ddd[.ddd] of at most 15 digits is an integer w < 2^53 over 10^f,
// f <= 15, both exact doubles, and IEEE division rounds w / 10^f correctly: the double
// from_chars gives, at a third of its cost on "%.2f" logs (perf: from_chars was 16 % of a
// 1e6-line `magcal fit`). Anything else (exponents, longer numbers, inf, nan) returns false
// and goes to from_chars.
bool parse_short_decimal(std::string_view text, double& value) {
  constexpr int kMaxDigits = 15;  // 10^15 < 2^53: every such integer is an exact double
  std::size_t i = 0;
  const bool negative = !text.empty() && text.front() == '-';
  if (negative) i = 1;
  std::uint64_t whole = 0;
  int digits = 0;
  int fraction_digits = 0;
  const std::size_t integer_begin = i;
  for (; i < text.size() && is_digit(text[i]) && digits <= kMaxDigits; ++i, ++digits) {
    whole = whole * 10 + static_cast<std::uint64_t>(text[i] - '0');
  }
  if (i == integer_begin) return false;
  if (i < text.size() && text[i] == '.') {
    const std::size_t fraction_begin = ++i;
    for (; i < text.size() && is_digit(text[i]) && digits <= kMaxDigits;
         ++i, ++digits, ++fraction_digits) {
      whole = whole * 10 + static_cast<std::uint64_t>(text[i] - '0');
    }
    if (i == fraction_begin) return false;
  }
  if (i != text.size() || digits > kMaxDigits) return false;
  const double magnitude =
      static_cast<double>(whole) / kPowersOfTen[static_cast<std::size_t>(fraction_digits)];
  value = negative ? -magnitude : magnitude;
  return true;
}

// Bytes readable past the end of any line handed to the reader: parse_plain_line loads 8
// bytes at a time. LineStream's buffer has them.
constexpr std::size_t kLineSlackBytes = 8;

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
constexpr std::uint64_t kIntegerPowersOfTen[] = {1,     10,     100,     1000,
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
  const bool negative = *p == '-';
  if (negative) ++p;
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
  value = negative ? -magnitude : magnitude;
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

NumberKind parse_number(std::string_view text, double& value) {
  if (text.empty()) return NumberKind::not_a_number;
  // from_chars rejects a leading '+', which some loggers write.
  if (text.front() == '+' && text.size() > 1 && text[1] != '-') text.remove_prefix(1);
  if (parse_short_decimal(text, value)) return NumberKind::finite;
  const char* first = text.data();
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(first, last, value);
  if (ec == std::errc::result_out_of_range && ptr == last) return NumberKind::out_of_range;
  if (ec != std::errc() || ptr != last) return NumberKind::not_a_number;
  if (!std::isfinite(value)) return NumberKind::non_finite;
  return NumberKind::finite;
}

bool is_number_token(std::string_view text) {
  double ignored = 0;
  const NumberKind kind = parse_number(text, ignored);
  return kind != NumberKind::not_a_number;
}

// True for a data line written with decimal commas: two or more fields separated by blanks,
// each a number once its one comma is read as a decimal point, one of them with a comma
// ("1,5 2,5 3,5"). Read the usual way it would be six fields, and the wrong three fitted.
bool uses_decimal_commas(std::string_view line) {
  std::size_t tokens = 0;
  bool any_comma = false;
  line = trim(line);
  while (!line.empty()) {
    std::size_t end = 0;
    while (end < line.size() && !is_blank(line[end])) ++end;
    std::string token(line.substr(0, end));
    const std::size_t comma = token.find(',');
    if (comma != std::string::npos) {
      if (token.find(',', comma + 1) != std::string::npos || comma == 0 ||
          comma + 1 == token.size() || !is_digit(token[comma - 1]) || !is_digit(token[comma + 1]))
        return false;
      token[comma] = '.';
      any_comma = true;
    }
    double ignored = 0;
    if (parse_number(token, ignored) != NumberKind::finite) return false;
    ++tokens;
    line = trim(line.substr(end));
  }
  return any_comma && tokens >= 2;
}

std::string list_names(const std::vector<std::string>& names) {
  std::string out;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += ", ";
    out += in_quotes(names[i]);
  }
  return out;
}

bool is_index_spec(const std::string& spec) {
  return !spec.empty() &&
         std::all_of(spec.begin(), spec.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// Lower case without the separators people put inside names: "Mag_X" -> "magx".
std::string normalised_name(std::string_view name) {
  std::string out;
  for (char c : name) {
    if (c == '_' || c == '.' || c == '-' || c == ' ') continue;
    out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  return out;
}

// Name stems before or after the axis letter, per sensor. One table: the magnetometer's pick the
// columns, the others' only warn.
constexpr std::array<const char*, 8> kMagnetometerStems{
    "m", "mag", "magn", "magnet", "magnetometer", "compass", "h", "field"};
constexpr std::array<const char*, 9> kOtherSensorStems{
    "a", "acc", "accel", "accelerometer", "g", "gyr", "gyro", "gyroscope", "w"};
// Suffixes that leave the meaning alone: none, "raw" or a unit in any spelling of the unit
// table (mx_raw, magx_ut, mag_x_gauss).
// A unit in parentheses or brackets reads as one after a separator: "magx(ut)", "mx[mg]".
bool is_name_suffix(std::string_view suffix) {
  if (suffix.size() >= 2 && ((suffix.front() == '(' && suffix.back() == ')') ||
                             (suffix.front() == '[' && suffix.back() == ']')))
    suffix = suffix.substr(1, suffix.size() - 2);
  if (suffix.empty() || suffix == "raw") return true;
  const std::optional<Unit> unit = parse_unit(suffix);
  return unit && *unit != Unit::unknown;
}

template <std::size_t N>
bool names_axis_of(std::string_view name, int axis, const std::array<const char*, N>& stems) {
  const std::string n = normalised_name(name);
  const char letter = "xyz"[axis];
  for (const char* stem : stems) {
    // magx, mxraw; xmag
    for (const std::string& head : {std::string(stem) + letter, std::string(1, letter) + stem})
      if (n.starts_with(head) && is_name_suffix(std::string_view(n).substr(head.size())))
        return true;
  }
  return false;
}

// A unit in parentheses or brackets closing a name, "MagX (uT)", "mag_x [uT]", "x (mG)": the
// name before it and the unit, which reads as the "_uT" suffix does.
std::optional<std::pair<std::string_view, Unit>> bracketed_unit(std::string_view name) {
  name = trim(name);
  if (name.empty() || (name.back() != ')' && name.back() != ']')) return std::nullopt;
  const std::size_t open = name.find_last_of(name.back() == ')' ? '(' : '[');
  if (open == std::string_view::npos) return std::nullopt;
  const std::optional<Unit> unit = parse_unit(trim(name.substr(open + 1, name.size() - open - 2)));
  if (!unit || *unit == Unit::unknown) return std::nullopt;
  return std::pair{trim(name.substr(0, open)), *unit};
}

// magcald's "x_uT" (parse_axis_column), or the same axis letter with its unit in brackets,
// "x (uT)".
std::optional<AxisColumn> axis_unit_column(std::string_view name) {
  if (auto column = parse_axis_column(name)) return column;
  const auto bracketed = bracketed_unit(name);
  if (!bracketed || bracketed->first.size() != 1) return std::nullopt;
  const int letter = std::tolower(static_cast<unsigned char>(bracketed->first[0]));
  if (letter < 'x' || letter > 'z') return std::nullopt;
  return AxisColumn{letter - 'x', bracketed->second};
}

// The axis and unit of a header name that gives both: an axis letter with a unit
// (axis_unit_column), or a magnetometer column with a unit after its last separator or in
// brackets, "mx_uT", "mag_x_mG", "MagX (uT)".
std::optional<AxisColumn> unit_named_column(std::string_view name) {
  if (auto column = axis_unit_column(name)) return column;
  std::string_view base;
  std::optional<Unit> unit;
  if (const auto bracketed = bracketed_unit(name)) {
    base = bracketed->first;
    unit = bracketed->second;
  } else {
    const std::size_t cut = name.find_last_of("_.- ");
    if (cut == std::string_view::npos) return std::nullopt;
    base = name.substr(0, cut);
    unit = parse_unit(name.substr(cut + 1));
  }
  if (!unit || *unit == Unit::unknown) return std::nullopt;
  for (int axis = 0; axis < 3; ++axis)
    if (names_axis_of(base, axis, kMagnetometerStems)) return AxisColumn{axis, *unit};
  return std::nullopt;
}

std::optional<int> other_sensor_axis(std::string_view name) {
  for (int axis = 0; axis < 3; ++axis) {
    if (names_axis_of(name, axis, kOtherSensorStems)) return axis;
  }
  return std::nullopt;
}

// The first name of each axis that `names_axis` (name, axis) takes, when there are all three.
template <typename NamesAxis>
std::optional<std::array<std::size_t, 3>> first_of_each_axis(const std::vector<std::string>& names,
                                                             NamesAxis names_axis) {
  std::array<std::size_t, 3> found{};
  for (int axis = 0; axis < 3; ++axis) {
    const auto it = std::find_if(names.begin(), names.end(),
                                 [&](const std::string& name) { return names_axis(name, axis); });
    if (it == names.end()) return std::nullopt;
    found[static_cast<std::size_t>(axis)] = static_cast<std::size_t>(it - names.begin());
  }
  return found;
}

// The columns a list of names gives the samples: a header's, or a JSON object's keys holding
// numbers (one rule for both). Magnetometer names (mx, "Mag X", "MagX (uT)"), else axis letters
// with a unit as magcald's GET /samples writes them ("x_uT", "x (uT)"), else bare axis letters
// ("x", "y", "z", any case), so a time column before them is passed over.
std::optional<std::array<std::size_t, 3>> named_columns(const std::vector<std::string>& names) {
  if (auto found = first_of_each_axis(names, is_magnetometer_name)) return found;
  if (auto found = first_of_each_axis(names, [](std::string_view name, int axis) {
        const auto column = axis_unit_column(name);
        return column && column->axis == axis;
      }))
    return found;
  return first_of_each_axis(names, [](std::string_view name, int axis) {
    name = trim(name);
    return name.size() == 1 && std::tolower(static_cast<unsigned char>(name[0])) == "xyz"[axis];
  });
}

// "key,value" ("key;value" in a ';' file): exactly one separator, with text on both sides.
bool is_key_value_pair(std::string_view line, char separator) {
  const auto at = line.find(separator);
  return at != std::string_view::npos && at > 0 && at + 1 < line.size() &&
         line.find(separator, at + 1) == std::string_view::npos;
}

// Drops an Arduino IDE serial-monitor timestamp, "12:01:02.345 -> " (its "Show timestamp").
std::string_view without_timestamp(std::string_view line) {
  const auto digits = [&line](std::size_t at, std::size_t count) {
    for (std::size_t i = at; i < at + count; ++i) {
      if (i >= line.size() || line[i] < '0' || line[i] > '9') return false;
    }
    return true;
  };
  // hh:mm:ss.mmm
  if (line.size() < 16 || !digits(0, 2) || line[2] != ':' || !digits(3, 2) || line[5] != ':' ||
      !digits(6, 2) || line[8] != '.' || !digits(9, 3)) {
    return line;
  }
  const std::size_t arrow = line.find("->", 12);
  if (arrow == std::string_view::npos || !trim(line.substr(12, arrow - 12)).empty()) return line;
  return trim(line.substr(arrow + 2));
}

// A serial record tag, "Raw:" in "Raw:1,2,3": letters and digits, then ':' (not a time).
// ASCII only, inline: the tag test runs on every line (std::isalnum is a call into the C
// library per character).
bool is_ascii_letter(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
}

std::optional<std::string_view> record_tag(std::string_view line) {
  if (line.empty() || !is_ascii_letter(line[0])) return std::nullopt;
  std::size_t i = 1;
  while (i < line.size() && (is_ascii_letter(line[i]) || (line[i] >= '0' && line[i] <= '9'))) ++i;
  if (i >= line.size() || line[i] != ':') return std::nullopt;
  return line.substr(0, i);
}

// A banner line of a sketch's setup, "Max Value: 800.00 uT", "Driver Ver: 1" (Adafruit's sensor
// sketches): a label of words (letters, digits, blanks, from a letter) closed by ':', then one
// or two numbers (a line without numbers is a header), or a rule ("-----", "=====") around
// them. No data line is either.
bool is_banner_line(std::string_view line) {
  constexpr std::size_t kMinRule = 3;
  if (line.size() >= kMinRule && line.find_first_not_of(line[0]) == std::string_view::npos &&
      std::string_view("-=*_~").find(line[0]) != std::string_view::npos)
    return true;
  const std::size_t colon = line.find(':');
  if (colon == std::string_view::npos || line.empty() || !is_ascii_letter(line[0])) return false;
  for (const char c : line.substr(0, colon))
    if (!is_ascii_letter(c) && !is_digit(c) && !is_blank(c)) return false;
  std::vector<std::string_view> rest;
  split_fields(line.substr(colon + 1), rest);
  const auto numbers = std::count_if(rest.begin(), rest.end(), is_number_token);
  return numbers > 0 && numbers < 3;
}

// A line the ascii decoder's parser may read as a labelled sample: a tagged record other than
// MotionCal's ("X: 12  Y: -5  Z: 300", "Mag: 1, 2, 3"), or one with '=', brackets or '|' ("x=12
// y=-5 z=300", "(12, -5, 300)"), none of which a field of numbers holds. Other lines are read by
// columns as before, so no file that was read reads otherwise.
bool may_be_labelled(std::string_view line) {
  if (const auto tag = record_tag(line)) {
    if (*tag == "Raw") return false;
    return std::none_of(kMotionCalOtherRecords.begin(), kMotionCalOtherRecords.end(),
                        [line](std::string_view record) { return line.starts_with(record); });
  }
  return line.find_first_of("=()[]|") != std::string_view::npos;
}

// 2 MiB, the x86-64 and arm64 (4 KiB pages) transparent huge page.
constexpr std::size_t kHugePageBytes = std::size_t{2} << 20;

// Asks for transparent huge pages under a large buffer about to be filled front to back. On
// this project's VM every first touch of a fresh 4 KiB page costs 5-20 us even after it is
// populated (the host backs the page): a 1e5-sample vector, 586 pages, took 8.5 ms of
// task-clock to fill against 4.2 ms on two huge pages. So from 1 MiB on a buffer is worth
// them. The range is widened to whole 4 KiB pages: when malloc mapped the buffer alone the
// page before it is the mapping's first. malloc has already written its header there, and a
// 2 MiB range holding one small page cannot fault in as a huge page, so that range is collapsed
// into one (MADV_COLLAPSE, Linux 6.1: it copies the one page). Advice only: without THP, or where
// madvise refuses, nothing changes.
void advise_huge_pages(const void* data, std::size_t bytes) {
  if (bytes < kHugePageBytes / 2) return;
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto first = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t begin = first / page * page;
  const std::uintptr_t end = (first + bytes + page - 1) / page * page;
  if (::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE) != 0) return;
#if defined(MADV_COLLAPSE)
  // Only the first huge page's range holds a page yet; the others would fail (none there).
  if (begin % kHugePageBytes == 0 && end - begin >= kHugePageBytes)
    ::madvise(reinterpret_cast<void*>(begin), kHugePageBytes, MADV_COLLAPSE);
#endif
}

// A capacity of at least `count` elements of `size` bytes whose allocation huge pages cover
// whole: from 1 MiB on, rounded up so that malloc maps a multiple of 2 MiB (glibc maps a large
// block alone, its size plus a 16-byte header rounded to pages), which Linux (6.7 on) places on
// a 2 MiB boundary. Elsewhere the mapping is merely a little larger than needed.
std::size_t huge_page_capacity(std::size_t count, std::size_t size) {
  constexpr std::size_t kMallocHeaderRoom = 64;  // over glibc's 16 bytes and its rounding
  const std::size_t bytes = count * size;
  if (bytes < kHugePageBytes / 2) return count;
  const std::size_t mapped =
      (bytes + kMallocHeaderRoom + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
  return (mapped - kMallocHeaderRoom) / size;
}

// Faults in the first `bytes` of a buffer about to be filled, in one call: in this VM every
// first touch of a page traps (perf of a 1e5-line `magcal fit`: 8 % in the stores into the
// sample vector). The kernel zeroes the same pages either way; only the traps go. Advice only:
// before Linux 5.14 (no MADV_POPULATE_WRITE) or where it is refused, the pages fault as before.
void populate(const void* data, std::size_t bytes) {
#if defined(MADV_POPULATE_WRITE)
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto first = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t begin = (first + page - 1) / page * page;
  const std::uintptr_t end = (first + bytes) / page * page;
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_POPULATE_WRITE);
#else
  (void)data;
  (void)bytes;
#endif
}

// MotionCal's magnetometer fields (magcal/motioncal_format.hpp), read in uT.
constexpr std::array<std::size_t, 3> kMotionCalRawColumns{kMotionCalRawFirstMagnetometerField,
                                                          kMotionCalRawFirstMagnetometerField + 1,
                                                          kMotionCalRawFirstMagnetometerField + 2};

// The reader's state: what has been seen so far.
enum class ReaderState {
  expecting_first_line,  // no non-comment line seen yet: the next one may be the header
  expecting_data,        // header (if any) handled, columns known or chosen by the next line
};

class SampleFileReader {
 public:
  // With a sink, the samples go to it a chunk at a time instead of into file_.samples.
  explicit SampleFileReader(const SampleFileOptions& options, const SampleChunkSink* sink = nullptr)
      : options_(options), sink_(sink) {
    if (sink_ != nullptr) chunk_.reserve(kScanChunkSamples);
    if (!options_.columns.empty() && options_.columns.size() != 3) {
      throw SampleFileError(0, "--columns needs exactly three columns, got " +
                                   std::to_string(options_.columns.size()));
    }
    for (const std::string& spec : options_.columns) {
      if (is_index_spec(spec)) {
        if (spec.size() > 9 || std::stoul(spec) == 0) {
          throw SampleFileError(
              0, "column index " + in_quotes(spec) + " is not a 1-based column number");
        }
      } else {
        needs_header_ = true;
      }
    }
    if (!options_.columns.empty() && !needs_header_) resolve_indices();
  }

  // One line of the input. The common data line is read here, inlined into the line loop:
  // feed_general's frame and saved registers alone cost ~30 instructions a line.
  [[gnu::always_inline]] void feed(std::string_view line, std::size_t line_number) {
    bytes_fed_ += line.size() + 1;
    if (!semicolon_separated_ && keep_plain_line(line)) return;
    feed_general(line, line_number);
  }

  // The first data line goes the general way: it sets the field count the others must have
  // (so once it is set, the columns are known and the header is behind). After it, a line the
  // one-scan parse fully understands is kept here; false for any other.
  [[gnu::always_inline]] bool keep_plain_line(std::string_view line) {
    if (field_count_ == 0 || json_keys_) return false;
    Eigen::Vector3d sample;
    const std::size_t fields = first_three_columns_
                                   ? parse_plain_line<true>(line, file_.columns, sample)
                                   : parse_plain_line<false>(line, file_.columns, sample);
    if (fields != field_count_) return false;
    keep(sample);
    return true;
  }

  void feed_general(std::string_view line, std::size_t line_number) {
    const std::string_view written = line;  // a ';' file's line before its commas are read
    if (semicolon_separated_) {
      line = with_semicolons_read(line);
      if (keep_plain_line(line)) return;
    }
    std::string_view trimmed = without_timestamp(trim(line));
    if (trimmed.empty()) return;
    if (trimmed.front() == '#') {
      take_chip_comment(trimmed, line_number);
      return;
    }
    if (trimmed.front() == '{') {
      feed_json(trimmed, line_number);
      return;
    }
    // Before the ';' test: "X: 1; Y: 2; Z: 3" is a labelled line, not a spreadsheet's.
    if (may_be_labelled(trimmed)) {
      if (const auto xyz = protocol::parse_ascii_line(trimmed)) {
        take_labelled(*xyz, record_tag(trimmed).value_or(""), line_number);
        return;
      }
    }
    // A ';' before any data line: a spreadsheet's export, whose commas are decimal commas.
    if (!semicolon_separated_ && field_count_ == 0 && trimmed.find(';') != std::string_view::npos) {
      semicolon_separated_ = true;
      trimmed = with_semicolons_read(trimmed);
    }
    bool motioncal_raw = false;
    if (const auto tag = record_tag(trimmed)) {
      if (*tag != "Raw") {
        ++file_.ignored_lines;
        return;
      }
      motioncal_raw = true;
      trimmed.remove_prefix(tag->size() + 1);
    }
    split_fields(trimmed, fields_);
    // Without all nine fields there is no magnetometer in the record, and its first three
    // numbers would be the accelerometer's.
    if (motioncal_raw && fields_.size() != kMotionCalRawFields) {
      skip_or_throw(line_number, "a MotionCal Raw: line has " +
                                     std::to_string(kMotionCalRawFields) + " fields, this one " +
                                     std::to_string(fields_.size()));
      return;
    }
    // Before the first sample only: after it, such a line is a bad data line as any other.
    const bool before_data = field_count_ == 0 && first_labelled_line_ == 0 && !json_keys_;
    if (!motioncal_raw && before_data && is_banner_line(trimmed)) {
      ++file_.ignored_lines;
      return;
    }
    if (state_ == ReaderState::expecting_first_line) {
      const auto numbers = std::count_if(fields_.begin(), fields_.end(), is_number_token);
      if (numbers == 0) {
        state_ = ReaderState::expecting_data;
        take_header(line_number, without_timestamp(trim(written)));
        return;
      }
      // A logger's metadata line before the header is one "key,value" pair ("Fs,50.00",
      // "Initialization time,60"; "Fs;50,00" in a ';' file); any other line with too few
      // numbers is a bad sample, and says so (or is skipped with skip_bad).
      if (numbers < 3 &&
          is_key_value_pair(without_timestamp(trim(written)), semicolon_separated_ ? ';' : ',')) {
        ++file_.ignored_lines;
        return;
      }
      state_ = ReaderState::expecting_data;
      if (needs_header_) {
        throw SampleFileError(line_number,
                              "line " + std::to_string(line_number) +
                                  ": --columns names columns but the file has no header line "
                                  "before its first data line (this line holds numbers)");
      }
    } else if (file_.header && !motioncal_raw &&
               repeats_header(without_timestamp(trim(written)), line_number)) {
      ++file_.ignored_lines;
      return;
    }
    if (!columns_known_ && motioncal_raw && options_.columns.empty()) {
      file_.columns = kMotionCalRawColumns;
      columns_known_ = true;
    }
    // A property of the file, so an error even with skip_bad: every line would be misread.
    if (field_count_ == 0 && !motioncal_raw && !semicolon_separated_ &&
        uses_decimal_commas(trimmed)) {
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " +
                                             decimal_commas_problem(trimmed));
    }
    // A later line with decimal commas among decimal points: named as such, not as a field
    // count, nor read as wrong numbers when its count happens to be right ("1,5 2,5 3,5" in a
    // file of six fields). The fast path leaves every such line here (parse_plain_line); one
    // without a comma cannot be one.
    if (field_count_ != 0 && !motioncal_raw && !semicolon_separated_ &&
        trimmed.find(',') != std::string_view::npos && uses_decimal_commas(trimmed)) {
      skip_or_throw(line_number, decimal_commas_problem(trimmed));
      return;
    }
    // Before the sample is parsed: fields the header's names cannot be matched to would be
    // read as the wrong axes.
    if (field_count_ == 0 && header_chose_columns_ && !motioncal_raw &&
        !header_fits_line(line_number)) {
      ++file_.skipped_lines;  // only reached with skip_bad
      return;
    }
    if (!columns_known_ && !choose_default_columns(line_number)) {
      ++file_.skipped_lines;  // only reached with skip_bad
      return;
    }
    std::string problem;
    Eigen::Vector3d sample;
    if (!parse_sample(sample, problem)) {
      if (options_.skip_bad) {
        ++file_.skipped_lines;
        return;
      }
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
    }
    // After the sample's own checks, whose messages say more ("too few fields").
    if (field_count_ != 0 && fields_.size() != field_count_) {
      skip_or_throw(line_number, std::to_string(fields_.size()) +
                                     " fields where the data lines have " +
                                     std::to_string(field_count_) + " (as line " +
                                     std::to_string(first_data_line_) + ", the first)");
      return;
    }
    if (field_count_ == 0) {
      if (file_.header && !header_chose_columns_ && !motioncal_raw && !header_width_matches())
        file_.warnings.push_back(header_width_problem(line_number));
      field_count_ = fields_.size();
      // The columns are known from here on (the data lines' count is set).
      first_three_columns_ = file_.columns == std::array<std::size_t, 3>{0, 1, 2};
      first_data_line_ = line_number;
    }
    if (motioncal_raw && options_.columns.empty()) {
      sample /= kMotionCalRawPerMicrotesla;  // a division: -51 becomes the double nearest -5.1
      ++file_.microtesla_samples;
    }
    keep(sample);
  }

  // The input's size in bytes, when known: the samples are reserved once for it after the
  // first lines show how long a line is, so they are not copied as they grow.
  void expect_bytes(std::size_t bytes) { expected_bytes_ = bytes; }

  // What is wrong with `line`, written with decimal commas and split into fields_.
  std::string decimal_commas_problem(std::string_view line) const {
    return in_quotes(line) + " is written with decimal commas, which would read as " +
           std::to_string(fields_.size()) +
           " fields; save the file with decimal points, or with ';' between the fields (then its "
           "commas are read as decimal points)";
  }

  // A malformed line that the line splitter found: skipped and counted with skip_bad.
  void skip_or_throw(std::size_t line_number, const std::string& problem) {
    if (options_.skip_bad) {
      ++file_.skipped_lines;
      return;
    }
    throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
  }

  SampleFile finish() {
    if (!pending_.empty()) settle_main_tag(std::nullopt);  // no tag on two lines: all kept
    // Every line the header was compared with was skipped for its width: none can be read.
    if (header_mismatch_line_ != 0 && field_count_ == 0 && file_.labelled_samples == 0) {
      throw SampleFileError(header_mismatch_line_,
                            header_mismatch_ + " (nor has any later line as many fields)");
    }
    if (needs_header_ && !file_.header && !json_keys_) {  // JSON lines name their keys
      throw SampleFileError(0, "--columns names columns but the file has no header line");
    }
    if (sink_ == nullptr) {
      file_.sample_count = file_.samples.size();
    } else if (!chunk_.empty()) {
      hand_on_chunk();
    }
    if (file_.microtesla_samples > 0 && file_.microtesla_samples != file_.sample_count) {
      throw SampleFileError(
          0, "the file mixes " + std::to_string(file_.microtesla_samples) +
                 " MotionCal Raw: lines (0.1 uT each) with " +
                 std::to_string(file_.sample_count - file_.microtesla_samples) +
                 " data lines of another form, whose unit is not known: one fit needs one unit");
    }
    check_labelled_forms();
    if (file_.microtesla_samples > 0) {
      file_.unit = Unit::microtesla;
      file_.unit_source = "MotionCal Raw: lines carry 0.1 uT, read in uT";
    }
    // A header before labelled lines (a sketch's banner, "HMC5883 Magnetometer Test") names no
    // column of theirs, so no unit either.
    if (file_.labelled_samples == 0) take_header_unit();
    return std::move(file_);
  }

 private:
  // A labelled line's x, y, z: no columns to choose, and its values as magcald's ascii decoder
  // hands them on in counts or --input-units (its unit words are ignored, as there).
  void take_labelled(const std::array<double, 3>& xyz, std::string_view tag,
                     std::size_t line_number) {
    // The columns would be ignored: an error even with skip_bad, as an unknown column is.
    if (!options_.columns.empty()) {
      throw SampleFileError(line_number,
                            "line " + std::to_string(line_number) +
                                " names its axes with labels, as every line of its form does: "
                                "--columns chooses fields of unlabelled lines; leave it out");
    }
    state_ = ReaderState::expecting_data;
    if (first_labelled_line_ == 0) {
      first_labelled_line_ = line_number;
      samples_before_labelled_ = file_.samples.size() + file_.sample_count + chunk_.size();
    }
    TagCount& count = labelled_tags_[std::string(tag)];
    if (count.lines++ == 0) count.first_line = line_number;
    const Eigen::Vector3d sample(xyz[0], xyz[1], xyz[2]);
    if (main_tag_) {
      if (tag == *main_tag_) {
        keep_labelled(sample);
      } else {
        skip_stray_line();
      }
      return;
    }
    pending_.push_back({sample, std::string(tag), line_number});
    if (count.lines == 2) settle_main_tag(std::string(tag));
  }

  // The capture's record is the first tag seen on two lines (a glitch line or a torn first
  // line comes before it at most once): its held lines are kept and the others skipped, as every
  // later line of another tag is; check_labelled_forms judges the skipped ones. nullopt (no tag
  // on two lines, at the end): every held line is kept, for check_labelled_forms to judge.
  void settle_main_tag(const std::optional<std::string>& tag) {
    main_tag_ = tag;
    for (const PendingLabelled& held : pending_) {
      if (!tag || held.tag == *tag || (held.line == first_labelled_line_ && first_may_be_torn())) {
        keep_labelled(held.sample);
      } else {
        skip_stray_line();
      }
    }
    pending_.clear();
  }

  void keep_labelled(const Eigen::Vector3d& sample) {
    ++file_.labelled_samples;
    keep(sample);
  }

  // A labelled line of another tag than the capture's: not fitted, and a bad line with skip_bad
  // when check_labelled_forms finds it a glitch (else the file is refused).
  void skip_stray_line() {
    if (options_.skip_bad) ++file_.skipped_lines;
  }

  // `cat /dev/ttyUSB0 > cap.txt` starts mid-line: the first labelled line may be torn ("ag: 1, 2,
  // 3") when it is the file's first data line, no header nor sample before it.
  bool first_may_be_torn() const { return samples_before_labelled_ == 0 && !file_.header; }

  // One form per file, as for Raw: lines: columns chosen for the data lines say nothing of the
  // labelled ones, and two forms in one capture are two sources more likely than one. But a torn
  // first line of another form or tag ("ag: 1, 2, 3", "2, 3") is kept (the fit's outlier rounds
  // take a torn number) with a warning.
  void check_labelled_forms() {
    if (file_.labelled_samples == 0) return;
    const std::size_t others = file_.sample_count - file_.labelled_samples;
    const std::string labelled = std::to_string(file_.labelled_samples) +
                                 " lines with axis labels (from line " +
                                 std::to_string(first_labelled_line_) + ")";
    if (others > 1)
      throw SampleFileError(0, "the file mixes " + labelled + " with " + std::to_string(others) +
                                   " data lines of another form: one fit reads one form");
    // Torn only as the file's first line: a header before it makes it a line of another form.
    const bool first_line_is_data = !file_.header.has_value();
    if (others == 1 && (samples_before_labelled_ != 1 || !first_line_is_data))
      throw SampleFileError(0, "the file mixes " + labelled +
                                   " with a data line of another form: one fit reads one form");
    if (others == 1)
      file_.warnings.push_back("one data line without labels among " + labelled +
                               ": taken as a torn first line");
    if (labelled_tags_.size() < 2) return;
    check_labelled_tags();
  }

  // Labelled lines of another tag than the capture's. A few among thousands ("Acc: 1, 2, 3" once
  // among 5000 "Mag:" lines) are a serial glitch: bad lines, skipped with skip_bad. A sketch
  // printing two sensors prints both at steady rates, the slower rarely at a hundredth of the
  // faster's: a second tag on more than 1 line in kLinesPerGlitch is two sensors, whose samples
  // one fit would mix, refused even with skip_bad.
  static constexpr std::size_t kLinesPerGlitch = 100;

  void check_labelled_tags() {
    const auto most = std::max_element(
        labelled_tags_.begin(), labelled_tags_.end(),
        [](const auto& a, const auto& b) { return a.second.lines < b.second.lines; });
    const auto named = [](const std::string& t) {
      return t.empty() ? std::string("no tag") : "the tag '" + t + ":'";
    };
    const auto where = [&](const std::string& tag, const TagCount& count) {
      return "line " + std::to_string(count.first_line) + " has " + named(tag) + " and " +
             std::to_string(most->second.lines) + " lines (from line " +
             std::to_string(most->second.first_line) + ") " + named(most->first);
    };
    std::size_t all_lines = 0;
    std::size_t stray = 0;
    const std::pair<const std::string, TagCount>* first_stray = nullptr;
    const std::pair<const std::string, TagCount>* torn = nullptr;
    for (const auto& entry : labelled_tags_) {
      all_lines += entry.second.lines;
      if (entry.first == most->first) continue;
      if (entry.second.lines == 1 && entry.second.first_line == first_labelled_line_ &&
          first_may_be_torn()) {
        torn = &entry;
        continue;
      }
      stray += entry.second.lines;
      if (first_stray == nullptr || entry.second.first_line < first_stray->second.first_line)
        first_stray = &entry;
    }
    if (first_stray != nullptr) {
      const std::string problem = where(first_stray->first, first_stray->second);
      // The lines skipped must be the strays: the record first seen twice is the most frequent.
      if (stray * kLinesPerGlitch > all_lines || main_tag_ != most->first)
        throw SampleFileError(first_stray->second.first_line,
                              problem +
                                  ": labelled lines of two records are likely two sensors; "
                                  "keep one record's lines (grep)");
      const std::string count = std::to_string(stray) + (stray == 1 ? " line" : " lines");
      if (!options_.skip_bad)
        throw SampleFileError(first_stray->second.first_line,
                              problem + ": " + count +
                                  " of another record among them, a serial glitch rather than a "
                                  "second sensor; give --skip-bad to skip " +
                                  (stray == 1 ? "it" : "them"));
      file_.warnings.push_back(problem + ": " + count + " of another record skipped as " +
                               (stray == 1 ? "a bad line" : "bad lines") + " (a serial glitch)");
    }
    if (torn != nullptr)
      file_.warnings.push_back(where(torn->first, torn->second) + ": taken as a torn first line");
  }

  // "# chip: qmc5883l" (chip_comment_line); other comments say nothing. Files joined together
  // (two GET /samples downloads) have more than one: another chip's samples in the same file
  // would be fitted as one sensor and exported in one chip's frame, so that is an error.
  void take_chip_comment(std::string_view comment, std::size_t line_number) {
    if (!comment.starts_with(kChipCommentPrefix)) return;
    std::string_view name = trim(comment.substr(kChipCommentPrefix.size()));
    ChipSource source = ChipSource::device;
    if (const auto open = name.rfind(" ("); open != std::string_view::npos && name.ends_with(')')) {
      if (const auto said = parse_chip_source(name.substr(open + 2, name.size() - open - 3))) {
        source = *said;
        name = trim(name.substr(0, open));
      }
    }
    const std::string line = "line " + std::to_string(line_number);
    if (chip_line_ != 0 && name != file_.chip) {
      throw SampleFileError(line_number, line + " names the chip " + in_quotes(name) + ", line " +
                                             std::to_string(chip_line_) + " " +
                                             in_quotes(file_.chip) +
                                             ": one file's samples are of one chip (files of "
                                             "two sensors joined?)");
    }
    if (chip_line_ == 0 && first_data_line_ != 0) {
      file_.warnings.push_back(line + " names the chip " + in_quotes(name) +
                               " after data lines (from line " + std::to_string(first_data_line_) +
                               "), taken as that chip's too");
    }
    if (chip_line_ == 0) chip_line_ = line_number;
    file_.chip = std::string(name);
    file_.chip_source = std::max(file_.chip_source, source);  // identified only if all say so
  }

  // The unit the header names the fitted columns in ("x_uT,y_uT,z_uT"), when it names one.
  void take_header_unit() {
    if (!file_.header || json_keys_) return;
    const std::vector<std::string>& names = *file_.header;
    std::array<std::optional<AxisColumn>, 3> named;
    std::string listed;
    for (std::size_t i = 0; i < 3; ++i) {
      if (file_.columns[i] >= names.size()) return;
      named[i] = unit_named_column(names[file_.columns[i]]);
      if (!named[i]) return;  // not all named by unit: the header fixes none
      listed += (i == 0 ? "" : ", ") + names[file_.columns[i]];
    }
    const Unit unit = named[0]->unit;
    const std::string where = "the header (line " + std::to_string(header_line_) + ")";
    if (named[1]->unit != unit || named[2]->unit != unit)
      throw SampleFileError(header_line_, where + " names the fitted columns " + listed +
                                              " in different units: one fit needs one unit");
    if (file_.unit != Unit::unknown && file_.unit != unit)
      throw SampleFileError(header_line_, where + " names the fitted columns " + listed + ", in " +
                                              to_string(unit) + ", but " + file_.unit_source);
    file_.unit = unit;
    file_.unit_source = "its header names the columns " + listed;
  }

  // Samples taken before the reservation is sized: enough lines to know their length.
  static constexpr std::size_t kLinesBeforeReserve = 64;

  // Once the samples are reserved (or there is no size to reserve for), a sample is one store.
  [[gnu::always_inline]] void keep(const Eigen::Vector3d& sample) {
    if (sink_ == nullptr && expected_bytes_ == 0) {
      file_.samples.push_back(sample);
      return;
    }
    keep_reserving(sample);
  }

  void keep_reserving(const Eigen::Vector3d& sample) {
    if (sink_ != nullptr) {
      chunk_.push_back(sample);
      if (chunk_.size() == kScanChunkSamples) hand_on_chunk();
      return;
    }
    file_.samples.push_back(sample);
    if (expected_bytes_ > 0 && file_.samples.size() == kLinesBeforeReserve) {
      // Bytes per sample so far, with an eighth to spare for a file whose lines grow longer.
      const std::size_t per_sample = std::max<std::size_t>(1, bytes_fed_ / kLinesBeforeReserve);
      file_.samples.reserve(huge_page_capacity(
          expected_bytes_ / per_sample * 9 / 8 + kLinesBeforeReserve, sizeof(Eigen::Vector3d)));
      advise_huge_pages(file_.samples.data(), file_.samples.capacity() * sizeof(Eigen::Vector3d));
      // The expected samples without the spare eighth, which a file of even lines leaves unused.
      populate(file_.samples.data(), expected_bytes_ / per_sample * sizeof(Eigen::Vector3d));
      expected_bytes_ = 0;
    }
  }

  // A line of a ';'-separated file as the usual rules read it: ';' a blank, ',' a decimal point.
  // Copied, with kLineSlackBytes after it for parse_plain_line.
  std::string_view with_semicolons_read(std::string_view line) {
    semicolon_line_.assign(line);
    for (char& c : semicolon_line_) {
      if (c == ';') c = ' ';
      if (c == ',') c = '.';
    }
    semicolon_line_.append(kLineSlackBytes, '\0');
    return std::string_view(semicolon_line_).substr(0, line.size());
  }

  // The chunk to the sink, then emptied (its capacity stays: one buffer for the whole scan).
  void hand_on_chunk() {
    file_.sample_count += chunk_.size();
    (*sink_)(std::span<const Eigen::Vector3d>(chunk_));
    chunk_.clear();
  }

  void resolve_indices() {
    for (std::size_t i = 0; i < 3; ++i) file_.columns[i] = std::stoul(options_.columns[i]) - 1;
    columns_known_ = true;
  }

  // `text`: the header line as written (a ';' file's before its commas are read).
  void take_header(std::size_t line_number, std::string_view text) {
    const std::vector<std::string> names = header_names(text, semicolon_separated_ ? ';' : ',');
    file_.header = names;
    header_line_ = line_number;
    if (options_.columns.empty()) {
      if (const auto columns = named_columns(names)) {
        file_.columns = *columns;
        columns_known_ = true;
        header_chose_columns_ = true;
        return;
      }
      // The default columns are chosen on the first data line; warn_if_other_sensor then.
      return;
    }
    if (!needs_header_) {
      warn_if_other_sensor();
      return;
    }
    for (std::size_t i = 0; i < 3; ++i) {
      const std::string& spec = options_.columns[i];
      if (is_index_spec(spec)) {
        file_.columns[i] = std::stoul(spec) - 1;
        continue;
      }
      const auto found = std::find(names.begin(), names.end(), spec);
      if (found == names.end()) {
        throw SampleFileError(line_number, "no column named " + in_quotes(spec) +
                                               "; the header (line " + std::to_string(line_number) +
                                               ") has: " + list_names(names));
      }
      file_.columns[i] = static_cast<std::size_t>(found - names.begin());
    }
    columns_known_ = true;
    header_chose_columns_ = true;
    warn_if_other_sensor();
  }

  // A line of names after the header, split into fields_: the header again (files joined, as
  // two GET /samples downloads are) is read past. One naming the fitted columns in a unit the
  // header does not is an error even with skip_bad: the samples after it are in another unit.
  // Any other is no header repeat, and malformed as before.
  bool repeats_header(std::string_view text, std::size_t line_number) const {
    if (std::any_of(fields_.begin(), fields_.end(), is_number_token)) return false;
    const std::vector<std::string> names = header_names(text, semicolon_separated_ ? ';' : ',');
    if (names == *file_.header) return true;
    const std::optional<Unit> unit = fitted_columns_unit(names);
    const std::optional<Unit> header_unit = fitted_columns_unit(*file_.header);
    if (!unit || unit == header_unit) return false;
    const auto fitted = [&](const std::vector<std::string>& n) {
      std::string listed;
      for (std::size_t i = 0; i < 3; ++i)
        listed += (i == 0 ? "" : ", ") + (file_.columns[i] < n.size() ? n[file_.columns[i]] : "-");
      return listed;
    };
    throw SampleFileError(line_number,
                          "line " + std::to_string(line_number) + " names the fitted columns " +
                              fitted(names) + ", in " + to_string(*unit) + ", the header (line " +
                              std::to_string(header_line_) + ") " + fitted(*file_.header) +
                              ": one fit needs one unit (files in two units joined?)");
  }

  // The one unit `names` give the fitted columns (x_uT,y_uT,z_uT), if they name one.
  std::optional<Unit> fitted_columns_unit(const std::vector<std::string>& names) const {
    std::optional<Unit> unit;
    for (std::size_t i = 0; i < 3; ++i) {
      if (file_.columns[i] >= names.size()) return std::nullopt;
      const auto named = unit_named_column(names[file_.columns[i]]);
      if (!named || (unit && named->unit != *unit)) return std::nullopt;
      unit = named->unit;
    }
    return unit;
  }

  // The header against the line in fields_: as many names as fields, a trailing comma on
  // either aside.
  bool header_width_matches() const {
    std::size_t name_count = file_.header->size();
    std::size_t field_count = fields_.size();
    if (name_count > 0 && file_.header->back().empty()) --name_count;
    if (field_count > 0 && fields_.back().empty()) --field_count;
    return name_count == field_count;
  }

  std::string header_width_problem(std::size_t line_number) const {
    return "the header (line " + std::to_string(header_line_) + ") has " +
           std::to_string(file_.header->size()) + " names but line " + std::to_string(line_number) +
           ", the first data line, has " + std::to_string(fields_.size()) + " fields";
  }

  // When the header's names chose the columns, a first data line of another width leaves them
  // unmatched to its fields: an error (every line would be misread). With skip_bad it is a bad
  // line like any other (a torn first line): false, and the next line is compared; finish()
  // throws when none matches.
  bool header_fits_line(std::size_t line_number) {
    if (header_width_matches()) return true;
    const std::string problem = header_width_problem(line_number) + kHeaderMismatchAdvice;
    if (!options_.skip_bad) throw SampleFileError(line_number, problem);
    if (header_mismatch_line_ == 0) {
      header_mismatch_line_ = line_number;
      header_mismatch_ = problem;
    }
    return false;
  }

  static constexpr char kHeaderMismatchAdvice[] =
      ": its names cannot be matched to the fields; choose the columns by number with --columns";

  // The fitted columns, when the header names them like an accelerometer's or a gyroscope's.
  void warn_if_other_sensor() {
    if (!file_.header) return;
    const std::vector<std::string>& names = *file_.header;
    for (std::size_t column : file_.columns) {
      if (column < names.size() && other_sensor_axis(names[column])) {
        file_.warnings.push_back("the fitted columns include " + in_quotes(names[column]) +
                                 ", named like another sensor's (accelerometer or gyroscope), "
                                 "not a magnetometer's; choose them with --columns");
        return;
      }
    }
  }

  // One JSON object per line. The keys are chosen on the first object and kept.
  void feed_json(std::string_view line, std::size_t line_number) {
    const auto bad = [&](const std::string& problem) {
      if (options_.skip_bad) {
        ++file_.skipped_lines;
        return;
      }
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
    };
    state_ = ReaderState::expecting_data;
    const nlohmann::json object = nlohmann::json::parse(line, nullptr, false);
    if (object.is_discarded() || !object.is_object()) {
      bad("not a JSON object");
      return;
    }
    if (!json_keys_) {
      json_keys_ = choose_json_keys(object);
      if (!json_keys_) {
        // The keys are a property of the file, so a wrong guess is an error even with skip_bad.
        throw SampleFileError(line_number,
                              "line " + std::to_string(line_number) +
                                  ": no magnetometer values found in the JSON object (keys like "
                                  "mx, mag_x, or \"mag\": [x, y, z]); name them with --columns");
      }
    }
    Eigen::Vector3d sample;
    for (int axis = 0; axis < 3; ++axis) {
      const nlohmann::json* value = &object;
      for (const std::string& step : (*json_keys_)[static_cast<std::size_t>(axis)]) {
        if (value->is_object() && value->contains(step)) {
          value = &(*value)[step];
        } else if (value->is_array() && !step.empty() && step[0] >= '0' && step[0] <= '2' &&
                   static_cast<std::size_t>(step[0] - '0') < value->size()) {
          value = &(*value)[static_cast<std::size_t>(step[0] - '0')];
        } else {
          bad("no value for the " + std::string(1, "xyz"[axis]) + " axis");
          return;
        }
      }
      if (!value->is_number() || !std::isfinite(value->get<double>())) {
        bad("the " + std::string(1, "xyz"[axis]) + " value is not a finite number");
        return;
      }
      sample[axis] = value->get<double>();
    }
    keep(sample);
  }

  // Paths (key steps; "0".."2" index an array) to the x, y and z values.
  using JsonPath = std::vector<std::string>;
  std::optional<std::array<JsonPath, 3>> choose_json_keys(const nlohmann::json& object) const {
    std::array<JsonPath, 3> paths;
    if (!options_.columns.empty()) {
      // --columns names the keys; "mag.x" reaches into an object.
      for (std::size_t axis = 0; axis < 3; ++axis) {
        std::string_view spec = options_.columns[axis];
        while (true) {
          const std::size_t dot = spec.find('.');
          paths[axis].emplace_back(spec.substr(0, dot));
          if (dot == std::string_view::npos) break;
          spec.remove_prefix(dot + 1);
        }
      }
      return paths;
    }
    std::vector<std::string> keys;  // the keys holding numbers, named as a header's names
    for (const auto& [key, value] : object.items())
      if (value.is_number()) keys.push_back(key);
    if (const auto columns = named_columns(keys)) {
      for (std::size_t axis = 0; axis < 3; ++axis) paths[axis] = {keys[(*columns)[axis]]};
      return paths;
    }
    for (const char* key : {"mag", "magnetometer", "compass", "m"}) {
      if (!object.contains(key)) continue;
      const nlohmann::json& inner = object[key];
      for (std::size_t axis = 0; axis < 3; ++axis) {
        if (inner.is_array() && inner.size() == 3) {
          paths[axis] = {key, std::string(1, static_cast<char>('0' + axis))};
        } else if (inner.is_object()) {
          paths[axis] = {key, std::string(1, "xyz"[axis])};
        } else {
          return std::nullopt;
        }
      }
      return paths;
    }
    return std::nullopt;
  }

  // No --columns: the first three fields of the first data line that are numbers. Returns
  // false (with skip_bad; throws otherwise) when the line has fewer than three; the next line
  // then decides.
  bool choose_default_columns(std::size_t line_number) {
    std::size_t found = 0;
    std::array<std::size_t, 3> chosen{};
    for (std::size_t i = 0; i < fields_.size() && found < 3; ++i) {
      if (is_number_token(fields_[i])) chosen[found++] = i;
    }
    if (found < 3) {
      if (options_.skip_bad) return false;
      std::string problem =
          fields_.size() < 3
              ? "too few fields (" + std::to_string(fields_.size()) + "), a sample needs 3"
              : "only " + std::to_string(found) + " of its fields are numbers, a sample needs 3";
      for (std::string_view field : fields_) {
        if (!is_number_token(field)) {
          problem += "; " + in_quotes(field) + " is not a number";
          break;
        }
      }
      throw SampleFileError(line_number, "line " + std::to_string(line_number) + ": " + problem);
    }
    file_.columns = chosen;
    columns_known_ = true;
    warn_if_other_sensor();
    return true;
  }

  bool parse_sample(Eigen::Vector3d& sample, std::string& problem) const {
    for (std::size_t axis = 0; axis < 3; ++axis) {
      const std::size_t column = file_.columns[axis];
      if (column >= fields_.size()) {
        problem = fields_.size() < 3
                      ? "too few fields (" + std::to_string(fields_.size()) + "), a sample needs 3"
                      : "column " + std::to_string(column + 1) + " is beyond the line's " +
                            std::to_string(fields_.size()) + " fields";
        return false;
      }
      const std::string_view text = fields_[column];
      double value = 0;
      const NumberKind kind = text.empty() ? NumberKind::not_a_number : parse_number(text, value);
      if (kind == NumberKind::finite) {
        sample[static_cast<Eigen::Index>(axis)] = value;
        continue;
      }
      // The error path only: build the message.
      const std::string where = "field " + std::to_string(column + 1);
      const std::string quoted_text = " " + in_quotes(text);
      switch (kind) {
        case NumberKind::non_finite:
          problem = where + quoted_text + " is not a finite number";
          break;
        case NumberKind::out_of_range:
          problem = where + quoted_text + " is out of range";
          break;
        case NumberKind::not_a_number:
        case NumberKind::finite:
          problem = text.empty() ? where + " is empty" : where + quoted_text + " is not a number";
          break;
      }
      return false;
    }
    return true;
  }

  const SampleFileOptions& options_;
  const SampleChunkSink* sink_;         // null: the samples are kept in file_.samples
  std::vector<Eigen::Vector3d> chunk_;  // with a sink: samples not yet handed on
  SampleFile file_;
  ReaderState state_ = ReaderState::expecting_first_line;
  bool needs_header_ = false;             // some column is given by name
  bool columns_known_ = false;            // file_.columns holds the columns to read
  bool header_chose_columns_ = false;     // the header's names picked file_.columns
  std::size_t header_mismatch_line_ = 0;  // with skip_bad: the first line skipped for its width
  std::string header_mismatch_;           // and why
  std::size_t header_line_ = 0;           // the header's line number, when there is one
  std::size_t chip_line_ = 0;             // the first "# chip:" line's number, when there is one
  std::vector<std::string_view> fields_;
  std::optional<std::array<JsonPath, 3>> json_keys_;  // chosen on the first JSON object
  std::size_t expected_bytes_ = 0;       // the input's size, until the samples are reserved for it
  std::size_t bytes_fed_ = 0;            // bytes of the lines fed so far
  std::size_t field_count_ = 0;          // fields of the first data line; 0 before it
  bool first_three_columns_ = false;     // file_.columns is {0, 1, 2}, once field_count_ is set
  std::size_t first_data_line_ = 0;      // its line number
  std::size_t first_labelled_line_ = 0;  // the first labelled sample's line number, or 0
  struct TagCount {
    std::size_t lines = 0, first_line = 0;
  };
  std::map<std::string, TagCount> labelled_tags_;  // by record tag ("Mag", "X"; "" for none)
  std::optional<std::string> main_tag_;            // the capture's record tag, once settled
  struct PendingLabelled {
    Eigen::Vector3d sample;
    std::string tag;
    std::size_t line = 0;
  };
  std::vector<PendingLabelled> pending_;     // labelled lines held until main_tag_ is settled
  std::size_t samples_before_labelled_ = 0;  // samples kept before the first labelled one
  bool semicolon_separated_ = false;         // fields separated by ';', commas decimal commas
  std::string semicolon_line_;               // the current line of such a file, as read
};

}  // namespace

namespace {

// Feeds a reader line by line from a source read into one buffer of kMaxLineBytes: a line is
// handed on as a view into the buffer, an unfinished one moved to the front before the next
// read. Nothing grows with the input. `read_some(into, room)` returns the bytes it put there, 0
// at the end, and throws SampleFileError on a read error.
class LineStream {
 public:
  explicit LineStream(SampleFileReader& reader)
      // kLineSlackBytes after the last byte a line can hold: parse_plain_line reads there.
      // Not zeroed as a whole (256 KiB, a memset and 64 page faults for a file of a few
      // lines): run() zeroes the slack after each read's bytes, the only unwritten bytes read.
      : reader_(reader), buffer_(new char[kMaxLineBytes + kLineSlackBytes]) {}

  template <typename ReadSome>
  void run(ReadSome&& read_some) {
    std::size_t held = 0;  // bytes of an unfinished line at the front of the buffer
    bool bom_checked = false;
    while (true) {
      const std::size_t got = read_some(buffer_.get() + held, kMaxLineBytes - held);
      std::memset(buffer_.get() + held + got, 0, kLineSlackBytes);
      const bool at_end = got == 0;
      std::string_view data(buffer_.get(), held + got);
      if (!bom_checked) {
        if (data.size() < 3 && !at_end) {  // too little yet to tell
          held = data.size();
          continue;
        }
        bom_checked = true;
        // A UTF-8 byte order mark (spreadsheet CSV exports write one) would glue onto the
        // first name.
        if (data.substr(0, 3) == "\xEF\xBB\xBF") data.remove_prefix(3);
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
      if (rest.size() == kMaxLineBytes) {  // no newline in a whole buffer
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
    const bool control = std::any_of(text.begin(), text.end(), [](char c) {
      const auto byte = static_cast<unsigned char>(c);
      return (byte < 0x20 && c != '\t' && c != '\r') || byte == 0x7f;
    });
    if (error.line() != line_number_ || !control) return error;
    return SampleFileError(error.line(),
                           std::string(error.what()) +
                               "; the line holds bytes that are not text: this looks like a "
                               "binary capture of the bridge",
                           true);
  }

  // A full buffer without a newline: malformed, or skipped up to its newline with skip_bad.
  void too_long() {
    if (discarding_) return;
    reader_.skip_or_throw(line_number_ + 1, "longer than " + std::to_string(kMaxLineBytes) +
                                                " bytes, not a sample line");
    discarding_ = true;
  }

  SampleFileReader& reader_;
  std::unique_ptr<char[]> buffer_;
  std::size_t line_number_ = 0;
  bool discarding_ = false;  // inside a line too long to hold
};

}  // namespace

SampleFile read_sample_text(std::string_view all, const SampleFileOptions& options) {
  SampleFileReader reader(options);
  LineStream lines(reader);
  lines.run([&all](char* into, std::size_t room) {
    const std::size_t got = std::min(room, all.size());
    if (got > 0) std::memcpy(into, all.data(), got);
    all.remove_prefix(got);
    return got;
  });
  return reader.finish();
}

SampleFile read_sample_file(std::istream& in, const SampleFileOptions& options) {
  SampleFileReader reader(options);
  LineStream lines(reader);
  lines.run([&in](char* into, std::size_t room) {
    in.read(into, static_cast<std::streamsize>(room));
    if (in.bad()) throw SampleFileError(0, "read error");
    return static_cast<std::size_t>(in.gcount());
  });
  return reader.finish();
}

namespace {

bool ends_with(const std::string& text, std::string_view suffix) {
  return text.size() >= suffix.size() &&
         std::string_view(text).substr(text.size() - suffix.size()) == suffix;
}

// The descriptor's fstat, for the reserve and for the identity of what was read.
struct stat stat_of(int fd, const std::string& path) {
  struct stat info {};
  if (::fstat(fd, &info) != 0) {
    throw SampleFileError(0, "cannot read '" + path + "': " + std::strerror(errno));
  }
  return info;
}

FileIdentity identity_of(const struct stat& info) {
  FileIdentity identity;
  identity.device = static_cast<std::uint64_t>(info.st_dev);
  identity.inode = static_cast<std::uint64_t>(info.st_ino);
  identity.size_bytes = static_cast<std::uint64_t>(info.st_size);
  identity.mtime_ns = static_cast<std::int64_t>(info.st_mtim.tv_sec) * 1'000'000'000 +
                      static_cast<std::int64_t>(info.st_mtim.tv_nsec);
  return identity;
}

int open_or_throw(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw SampleFileError(0, "cannot open '" + path + "': " + std::strerror(errno));
  return fd;
}

// Both readers of a path keep the samples (sink null) or hand them to the sink.
SampleScan read_plain(const std::string& path, const SampleFileOptions& options,
                      const SampleChunkSink* sink) {
  const int fd = open_or_throw(path);
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  const struct stat info = stat_of(fd, path);
  SampleFileReader reader(options, sink);
  if (S_ISREG(info.st_mode) && info.st_size > 0) {
    reader.expect_bytes(static_cast<std::size_t>(info.st_size));
  }
  LineStream lines(reader);
  lines.run([&](char* into, std::size_t room) {
    while (true) {
      const ssize_t got = ::read(fd, into, room);
      if (got >= 0) return static_cast<std::size_t>(got);
      if (errno != EINTR) {
        throw SampleFileError(0, "cannot read '" + path + "': " + std::strerror(errno));
      }
    }
  });
  SampleFile file = reader.finish();
  return {std::move(file), identity_of(info), identity_of(stat_of(fd, path))};
}

SampleScan read_gzip(const std::string& path, const SampleFileOptions& options,
                     const SampleChunkSink* sink) {
  // Opened here rather than by gzopen, for the descriptor's fstat.
  const int fd = open_or_throw(path);
  const std::unique_ptr<gzFile_s, int (*)(gzFile)> file(gzdopen(fd, "rb"), &gzclose);
  if (!file) {
    ::close(fd);
    throw SampleFileError(0, "cannot open '" + path + "': out of memory for gzip");
  }
  const struct stat info = stat_of(fd, path);
  gzbuffer(file.get(), 1 << 17);
  SampleFileReader reader(options, sink);
  LineStream lines(reader);
  lines.run([&](char* into, std::size_t room) {
    const int got = gzread(file.get(), into, static_cast<unsigned>(room));
    if (got > 0) return static_cast<std::size_t>(got);
    int code = Z_OK;
    std::string_view message = gzerror(file.get(), &code);
    // zlib's end of a cut-off stream is a 0 with Z_BUF_ERROR, not an error: without this a
    // truncated file would be fitted on its first part without a word.
    if (code == Z_BUF_ERROR) {
      throw SampleFileError(0, "'" + path + "' is cut short: its gzip data ends early");
    }
    if (got < 0) {
      // zlib names the stream "<fd:N>: " before its message (gzdopen's name for it).
      if (const auto colon = message.find(": ");
          message.starts_with("<fd:") && colon != message.npos)
        message.remove_prefix(colon + 2);
      throw SampleFileError(0, "'" + path + "' is not valid gzip data: " +
                                   (code == Z_ERRNO ? std::strerror(errno) : std::string(message)));
    }
    return static_cast<std::size_t>(got);
  });
  SampleFile samples = reader.finish();
  return {std::move(samples), identity_of(info), identity_of(stat_of(fd, path))};
}

SampleScan read_path(const std::string& path, const SampleFileOptions& options,
                     const SampleChunkSink* sink) {
  if (ends_with(path, ".gz")) return read_gzip(path, options, sink);
  return read_plain(path, options, sink);
}

}  // namespace

SampleFile read_sample_path(const std::string& path, const SampleFileOptions& options) {
  return read_path(path, options, nullptr).file;
}

SampleScan scan_sample_path(const std::string& path, const SampleFileOptions& options,
                            const SampleChunkSink& sink) {
  return read_path(path, options, &sink);
}

bool is_magnetometer_name(std::string_view name, int axis) {
  return axis >= 0 && axis < 3 && names_axis_of(name, axis, kMagnetometerStems);
}

std::vector<std::string> parse_column_list(const std::string& text) {
  std::vector<std::string> columns;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    const std::string entry(trim(std::string_view(text).substr(
        start, comma == std::string::npos ? std::string::npos : comma - start)));
    if (entry.empty()) throw std::invalid_argument("--columns '" + text + "' has an empty entry");
    columns.push_back(entry);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  if (columns.size() != 3) {
    throw std::invalid_argument("--columns '" + text + "' needs exactly three columns, got " +
                                std::to_string(columns.size()));
  }
  return columns;
}

}  // namespace magcal::input
