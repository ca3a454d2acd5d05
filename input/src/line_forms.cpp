// Metadata pairs, banners, timestamps, record tags and labelled-line candidates.
#include "line_forms.hpp"

#include <algorithm>
#include <vector>

#include "magcal/motioncal_format.hpp"
#include "numbers.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

namespace {

// ASCII only, inline: the tag test runs on every line (std::isalnum is a call into the C
// library per character).
bool is_ascii_letter(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
}

// "key,value" ("key;value" in a ';' file): exactly one separator, with text on both sides, the
// key no number (a torn data line "2.5,-3" is no pair, and is read as data lines are).
bool is_key_value_pair(std::string_view line, char separator) {
  const auto at = line.find(separator);
  return at != std::string_view::npos && at > 0 && at + 1 < line.size() &&
         line.find(separator, at + 1) == std::string_view::npos &&
         !is_number_token(trim(line.substr(0, at)));
}

}  // namespace

bool is_metadata_line(std::string_view trimmed, std::string_view written,
                      const std::vector<std::string_view>& fields, char separator) {
  // Control bytes are no words: a binary capture's line stays a bad data line.
  if (holds_control_bytes(written)) return false;
  const auto numbers = std::count_if(fields.begin(), fields.end(), is_number_token);
  if (numbers == 0) return is_banner_line(trimmed);  // a "-----" rule; else a line of names
  const auto words = std::count_if(fields.begin(), fields.end(), [](std::string_view field) {
    return !field.empty() && !is_number_token(field);
  });
  return words > numbers || (numbers < 3 && is_key_value_pair(written, separator)) ||
         is_banner_line(trimmed);
}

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

std::optional<std::string_view> record_tag(std::string_view line) {
  if (line.empty() || !is_ascii_letter(line[0])) return std::nullopt;
  std::size_t i = 1;
  while (i < line.size() && (is_ascii_letter(line[i]) || (line[i] >= '0' && line[i] <= '9'))) ++i;
  if (i >= line.size() || line[i] != ':') return std::nullopt;
  return line.substr(0, i);
}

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

bool may_be_labelled(std::string_view line) {
  if (const auto tag = record_tag(line)) {
    if (*tag == "Raw") return false;
    return std::none_of(kMotionCalOtherRecords.begin(), kMotionCalOtherRecords.end(),
                        [line](std::string_view record) { return line.starts_with(record); });
  }
  return line.find_first_of("=()[]|") != std::string_view::npos;
}

}  // namespace magcal::input::detail
