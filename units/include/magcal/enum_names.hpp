// Enum <-> string as one table per enum: every row is a value and a spelling. The first row of
// a value is how it is printed; later rows of the same value are aliases that parsing also
// accepts. Both directions read the same table, so a spelling cannot be added to one only.
#pragma once

#include <algorithm>
#include <cstddef>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>

namespace magcal {

template <class Enum>
struct EnumName {
  Enum value;
  const char* name;
};

// The printed spelling of `value`, or `otherwise` for a value the table lacks.
template <class Enum, std::size_t N>
constexpr const char* name_of(const EnumName<Enum> (&table)[N], Enum value, const char* otherwise) {
  for (const EnumName<Enum>& row : table)
    if (row.value == value) return row.name;
  return otherwise;
}

// The value spelled `text` (exactly, any row), or nullopt.
template <class Enum, std::size_t N>
constexpr std::optional<Enum> parse_name(const EnumName<Enum> (&table)[N], std::string_view text) {
  for (const EnumName<Enum>& row : table)
    if (text == row.name) return row.value;
  return std::nullopt;
}

// Whether `a` and `b` are one name but for ASCII case: the one rule for the names a person types
// (units, chips, drivers: "UT" is uT, "QMC5883L" is qmc5883l).
constexpr bool same_name_any_case(std::string_view a, std::string_view b) {
  const auto lower = [](char c) {
    return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c;
  };
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (lower(a[i]) != lower(b[i])) return false;
  return true;
}

// The value spelled `text` in any case (same_name_any_case), or nullopt.
template <class Enum, std::size_t N>
constexpr std::optional<Enum> parse_name_any_case(const EnumName<Enum> (&table)[N],
                                                  std::string_view text) {
  for (const EnumName<Enum>& row : table)
    if (same_name_any_case(text, row.name)) return row.value;
  return std::nullopt;
}

// The printed spelling of every value of `table` but those in `except`, in the table's order,
// joined by ", " ("binary, ascii, motioncal"): what an error lists as accepted. Aliases are
// left out.
template <class Enum, std::size_t N>
std::string spellings(const EnumName<Enum> (&table)[N], std::initializer_list<Enum> except = {}) {
  std::string out;
  for (std::size_t i = 0; i < N; ++i) {
    const Enum value = table[i].value;
    const bool alias =
        std::any_of(table, table + i, [&](const auto& r) { return r.value == value; });
    if (alias || std::find(except.begin(), except.end(), value) != except.end()) continue;
    out += (out.empty() ? "" : ", ") + std::string(table[i].name);
  }
  return out;
}

}  // namespace magcal
