// Columns found by their names (header names, JSON keys, --columns).
#include "column_names.hpp"

#include <algorithm>
#include <cctype>
#include <stdexcept>
#include <utility>

#include "magcal/input/sample_file.hpp"
#include "text_fields.hpp"

namespace magcal::input::detail {

namespace {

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
// "b" and "magneticfield" as physics and phyphox write the field: Bx, "Magnetic Field x (µT)".
constexpr std::array<const char*, 10> kMagnetometerStems{
    "m", "mag", "magn", "magnet", "magnetometer", "compass", "h", "field", "b", "magneticfield"};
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

// Names of a time column, normalised: what a logger writes before the samples ("Time (s)",
// timestamp, millis, ArduPilot's TimeUS), then a time unit closing it (time_ms, t_s).
constexpr std::array<const char*, 13> kTimeStems{
    "t",     "time",   "timestamp", "ts",       "millis", "micros", "elapsed",
    "epoch", "uptime", "date",      "datetime", "clock",  "ticks"};
constexpr std::array<const char*, 9> kTimeUnits{"",   "s",         "sec", "seconds", "ms",
                                                "us", "\xc2\xb5s", "ns",  "min"};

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

}  // namespace

bool is_time_name(std::string_view name) {
  std::string n = normalised_name(trim(name));
  // "Time (s)", "t [ms]": the unit in brackets, whatever it is.
  if (!n.empty() && (n.back() == ')' || n.back() == ']'))
    n.erase(std::min(n.size(), n.find_last_of(n.back() == ')' ? '(' : '[')));
  return std::any_of(kTimeStems.begin(), kTimeStems.end(), [&n](std::string_view stem) {
    return n.starts_with(stem) &&
           std::any_of(kTimeUnits.begin(), kTimeUnits.end(), [&](std::string_view unit) {
             return std::string_view(n).substr(stem.size()) == unit;
           });
  });
}

bool is_index_spec(const std::string& spec) {
  return !spec.empty() &&
         std::all_of(spec.begin(), spec.end(), [](char c) { return c >= '0' && c <= '9'; });
}

std::vector<std::size_t> columns_named(const std::vector<std::string>& names,
                                       std::string_view spec) {
  if (const auto exact = std::find(names.begin(), names.end(), spec); exact != names.end())
    return {static_cast<std::size_t>(exact - names.begin())};
  const std::string wanted = normalised_name(spec);
  std::vector<std::size_t> found;
  for (std::size_t i = 0; i < names.size(); ++i)
    if (!wanted.empty() && normalised_name(names[i]) == wanted) found.push_back(i);
  return found;
}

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

}  // namespace magcal::input::detail

namespace magcal::input {

bool is_magnetometer_name(std::string_view name, int axis) {
  return axis >= 0 && axis < 3 && detail::names_axis_of(name, axis, detail::kMagnetometerStems);
}

std::vector<std::string> parse_column_list(const std::string& text) {
  std::vector<std::string> columns;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    const std::string entry(detail::trim(std::string_view(text).substr(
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
  // One column written twice ("1,1,2", "mx,my,mx"). A name and the number of one column, or
  // names alike but for case, show only against the header: the reader refuses those.
  const auto column_number = [](const std::string& spec) {
    const std::size_t digits = spec.find_first_not_of('0');
    return digits == std::string::npos ? std::string("0") : spec.substr(digits);
  };
  for (std::size_t i = 0; i < 3; ++i) {
    for (std::size_t j = i + 1; j < 3; ++j) {
      const bool indices = detail::is_index_spec(columns[i]) && detail::is_index_spec(columns[j]);
      if (indices ? column_number(columns[i]) == column_number(columns[j])
                  : columns[i] == columns[j])
        throw std::invalid_argument("--columns '" + text + "' gives " + (indices ? "column " : "") +
                                    "'" + columns[j] +
                                    "' twice: x, y and z need three different columns");
    }
  }
  return columns;
}

}  // namespace magcal::input
