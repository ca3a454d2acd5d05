// `--units U` and its alias `--input-units U` of `magcal fit` and `magcal verify`: the unit of
// the samples in FILE. One pair of rows, spliced into both option tables, so the two commands
// spell, explain and check them alike.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/report/report.hpp"

namespace magcal::programs {

// --units and --input-units name one fact: a second that disagrees is an error, not a silent
// override by whichever came last.
inline void set_sample_units(report::Units& units, const std::string& text) {
  const auto parsed = report::parse_units(text);
  if (!parsed) throw std::invalid_argument("is not one of " + unit_names());
  if (units != report::Units::unknown && units != *parsed)
    throw std::invalid_argument(std::string("contradicts the unit given before (") +
                                report::to_string(units) + ")");
  units = *parsed;
}

// The samples' unit: the one FILE fixes (MotionCal Raw: lines, a header's x_uT,y_uT,z_uT), else
// --units. A --units that contradicts the file is a usage error naming both; one that agrees is
// fine.
inline report::Units sample_units(report::Units given, const input::SampleFile& file,
                                  const std::string& name) {
  if (file.unit == report::Units::unknown) return given;
  if (given != report::Units::unknown && given != file.unit)
    throw cli::UsageError(std::string("--units ") + report::to_string(given) + " contradicts " +
                          name + ", in " + report::to_string(file.unit) + ": " + file.unit_source +
                          " (give --units " + report::to_string(file.unit) + " or none)");
  return file.unit;
}

// The two rows for a command whose options keep the unit where `units_of` finds it; `help` is
// what the unit is used for by that command.
template <class Target, report::Units& (*units_of)(Target&)>
std::vector<cli::Option<Target>> units_option_rows(std::string_view help) {
  const auto set = [](Target& o, const std::string& v) { set_sample_units(units_of(o), v); };
  return {{{"units", "U", "", help}, set}, {{"input-units", "U", "", "the same as --units"}, set}};
}

}  // namespace magcal::programs
