// The general parse of a field as a number.
#include "numbers.hpp"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <string>
#include <system_error>

#include "text_fields.hpp"

namespace magcal::input::detail {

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

}  // namespace magcal::input::detail
