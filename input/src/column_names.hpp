// Columns found by their names: a header's magnetometer, unit and axis names, the same rule for a
// JSON object's keys, and the --columns specs. Internal to input/ (is_magnetometer_name and
// parse_column_list are the public ones, in sample_file.hpp).
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "magcal/units.hpp"

namespace magcal::input::detail {

// A --columns entry that is a column number ("4"), not a name.
bool is_index_spec(const std::string& spec);

// The header's columns a --columns name gives: the first name written as it is, else every
// name equal to it as the header's own names are compared (is_magnetometer_name: case and '_',
// '.', '-', ' ' ignored, so "magx" gives "MagX"). More than one: the name is ambiguous.
std::vector<std::size_t> columns_named(const std::vector<std::string>& names,
                                       std::string_view spec);

// The axis and unit of a header name that gives both: an axis letter with a unit
// (axis_unit_column), or a magnetometer column with a unit after its last separator or in
// brackets, "mx_uT", "mag_x_mG", "MagX (uT)".
std::optional<AxisColumn> unit_named_column(std::string_view name);

// A name that says a time column ("Time (s)", timestamp, t, millis, TimeUS, time_ms), which the
// default columns pass over.
bool is_time_name(std::string_view name);

// The axis of a name that says another sensor's (ax, gyro_x, ...), which only warns.
std::optional<int> other_sensor_axis(std::string_view name);

// The columns a list of names gives the samples: a header's, or a JSON object's keys holding
// numbers (one rule for both). Magnetometer names (mx, "Mag X", "MagX (uT)"), else axis letters
// with a unit as magcald's GET /samples writes them ("x_uT", "x (uT)"), else bare axis letters
// ("x", "y", "z", any case), so a time column before them is passed over.
std::optional<std::array<std::size_t, 3>> named_columns(const std::vector<std::string>& names);

}  // namespace magcal::input::detail
