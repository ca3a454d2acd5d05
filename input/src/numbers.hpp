// A field read as a number: the general parse (from_chars behind Clinger's fast path) and the
// decimal-comma test. The one-scan parse of a whole data line is plain_line.hpp's. Internal to
// input/.
#pragma once

#include <string_view>

namespace magcal::input::detail {

enum class NumberKind {
  finite,        // a number we can use
  non_finite,    // NaN or Inf spelled out
  out_of_range,  // a number too large for a double, e.g. 1e999
  not_a_number,  // anything else (including empty)
};

// 10^f for the f fraction digits of a short decimal (parse_short_decimal, parse_plain_line).
inline constexpr double kPowersOfTen[] = {1e0, 1e1, 1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                          1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};

inline bool is_digit(char c) {
  return c >= '0' && c <= '9';
}

// Clinger's fast path (W. D. Clinger, "How to read floating point numbers accurately", PLDI
// 1990): a plain decimal [-]ddd[.ddd] of at most 15 digits is an integer w < 2^53 over 10^f,
// f <= 15, both exact doubles, and IEEE division rounds w / 10^f correctly: the double
// from_chars gives, at a third of its cost on "%.2f" logs (perf: from_chars was 16 % of a
// 1e6-line `magcal fit`). Anything else (exponents, longer numbers, inf, nan) returns false
// and goes to from_chars.
bool parse_short_decimal(std::string_view text, double& value);

// A field's number and what kind it is; a leading '+' is taken, as some loggers write it.
NumberKind parse_number(std::string_view text, double& value);

// True for a field that is a number of any kind (finite, NaN, Inf or out of range).
bool is_number_token(std::string_view text);

// True for a data line written with decimal commas: two or more fields separated by blanks,
// each a number once its one comma is read as a decimal point, one of them with a comma
// ("1,5 2,5 3,5"). Read the usual way it would be six fields, and the wrong three fitted.
bool uses_decimal_commas(std::string_view line);

}  // namespace magcal::input::detail
