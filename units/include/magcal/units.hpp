// The units a magnetometer reading can be in: one table, used by the decoders (to convert a
// binary frame by its own gain), the fit (to sanity-check the field), the result JSON and the
// exports (to convert to what an autopilot wants), and every --units option.
#pragma once

#include <array>
#include <cctype>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

#include "magcal/enum_names.hpp"

namespace magcal {

enum class Unit {
  unknown,     // not declared
  counts,      // raw register counts: their size depends on the chip's gain setting
  microtesla,  // uT
  gauss,       // G (the datasheets' unit: sensitivity is given in LSB/gauss)
  milligauss,  // mG (ArduPilot's COMPASS_OFS_* unit)
};

struct UnitInfo {
  Unit unit;
  const char* name;  // the spelling written in results, headers and comments
  // How many of this unit make one gauss; 0 when the unit is not a physical one.
  // 1 G = 100 uT = 1000 mG (1 T = 10^4 G).
  double per_gauss;
  std::array<const char*, 4> aliases;  // also accepted by parse_unit (any case)
  const char* symbol;                  // what the page shows, e.g. G for gauss
};

inline constexpr std::array<UnitInfo, 5> kUnits = {{
    {Unit::unknown, "unknown", 0, {"unknown", "", "", ""}, "unknown"},
    {Unit::counts, "counts", 0, {"counts", "count", "lsb", ""}, "counts"},
    {Unit::microtesla, "uT", 100, {"ut", "\xc2\xb5t", "microtesla", ""}, "\xc2\xb5T"},
    {Unit::gauss, "gauss", 1, {"gauss", "g", "ga", ""}, "G"},
    {Unit::milligauss, "mG", 1000, {"mg", "milligauss", "mga", ""}, "mG"},
}};

inline const UnitInfo& unit_info(Unit unit) {
  for (const UnitInfo& info : kUnits)
    if (info.unit == unit) return info;
  return kUnits[0];
}

// "unknown", "counts", "uT", "gauss" or "mG".
inline const char* to_string(Unit unit) {
  return unit_info(unit).name;
}

// The units a --units option takes, as printed: "counts, uT, gauss, mG".
inline std::string unit_names() {
  std::string out;
  for (const UnitInfo& info : kUnits)
    if (info.unit != Unit::unknown) out += (out.empty() ? "" : ", ") + std::string(info.name);
  return out;
}

// Accepts every alias of kUnits in any case ("uT", "ut", "µT", "microtesla", "mG", ...).
inline std::optional<Unit> parse_unit(std::string_view text) {
  if (text.empty()) return std::nullopt;
  for (const UnitInfo& info : kUnits)
    for (const char* alias : info.aliases)
      if (*alias != '\0' && same_name_any_case(text, alias)) return info.unit;
  return std::nullopt;
}

// The name of a column of samples of axis 0..2 (x, y, z) in `unit`, as magcald's GET /samples
// writes it and `magcal fit` reads it: "x_uT", "y_gauss", "z_mG", "x_counts".
inline std::string axis_column_name(int axis, Unit unit) {
  return std::string(1, "xyz"[axis % 3]) + "_" + to_string(unit);
}

// The header line of x, y, z columns in `unit`, as GET /samples and the state dir's
// samples.csv write it: "x_uT,y_uT,z_uT" (no line end).
inline std::string axis_columns_header(Unit unit) {
  return axis_column_name(0, unit) + "," + axis_column_name(1, unit) + "," +
         axis_column_name(2, unit);
}

struct AxisColumn {
  int axis;  // 0 x, 1 y, 2 z
  Unit unit;
};

// The axis and unit of a column named as axis_column_name names them, in any case and any
// spelling parse_unit takes: "x_uT", "X_UT", "y_microtesla", "z_mG", "x_counts" (not unknown).
inline std::optional<AxisColumn> parse_axis_column(std::string_view name) {
  if (name.size() < 3 || name[1] != '_') return std::nullopt;
  const int letter = std::tolower(static_cast<unsigned char>(name[0]));
  if (letter < 'x' || letter > 'z') return std::nullopt;
  const std::optional<Unit> unit = parse_unit(name.substr(2));
  if (!unit || *unit == Unit::unknown) return std::nullopt;
  return AxisColumn{letter - 'x', *unit};
}

// True for uT, gauss and mG: a value in them means the same field whatever the gain.
inline bool is_physical(Unit unit) {
  return unit_info(unit).per_gauss > 0;
}

// Factor taking a value in `from` to `to`; nullopt unless both are physical (or equal).
inline std::optional<double> conversion_factor(Unit from, Unit to) {
  if (from == to) return 1.0;
  if (!is_physical(from) || !is_physical(to)) return std::nullopt;
  return unit_info(to).per_gauss / unit_info(from).per_gauss;
}

// Factor taking raw counts at `lsb_per_gauss` (the chip's sensitivity at its gain setting) to a
// physical unit; nullopt for a non-physical target or a non-positive sensitivity.
inline std::optional<double> counts_factor(double lsb_per_gauss, Unit to) {
  if (!is_physical(to) || !(lsb_per_gauss > 0)) return std::nullopt;
  return unit_info(to).per_gauss / lsb_per_gauss;
}

// The index of the first sample that `factor` would make infinite (a finite 1e308 uT is inf in
// mG), nullopt when every one converts: checked before any sample changes, so a refusal names
// the sample and leaves them as they were. Samples: a vector of Eigen vectors, or alike.
template <typename Samples>
std::optional<std::size_t> first_unconvertible(const Samples& samples, double factor) {
  for (std::size_t i = 0; i < samples.size(); ++i) {
    if (!(samples[i] * factor).allFinite()) return i;
  }
  return std::nullopt;
}

}  // namespace magcal
