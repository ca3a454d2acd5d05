// `--driver D`, `--external` and `--orient N` of `magcal fit` and `magcal run`: where and how
// the compass sits, for the ardupilot and px4 exports. One set of rows, spliced into both option
// tables; the values are checked by report::set_export_option, the function magcald's
// `GET /result?format=` query parameters of the same names go through.
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "magcal/cli/option_table.hpp"
#include "magcal/report/report.hpp"

namespace magcal::programs {

// Stores one export option; a bad value is a usage error naming the option ("--driver 'foo' is
// not one of ...").
template <class Target, report::ExportOptions& (*export_of)(Target&)>
void set_export(Target& o, const char* name, const std::string& value) {
  try {
    report::set_export_option(export_of(o), name, value);
  } catch (const std::invalid_argument& error) {
    throw cli::UsageError(std::string("--") + error.what());
  }
}

// --driver's default as --help says it: where the command finds the samples' chip
// ("the daemon's chip"), else report::kDefaultDriver, the fallback the exports use.
inline std::string driver_default_text(std::string_view chip_source) {
  return std::string(chip_source) + ", else " + report::to_string(report::kDefaultDriver);
}

// The three rows for a command whose options keep the export options where `export_of` finds
// them. `driver_default` (driver_default_text) must outlive the table.
template <class Target, report::ExportOptions& (*export_of)(Target&)>
std::vector<cli::Option<Target>> export_option_rows(std::string_view driver_default) {
  using V = const std::string&;
  constexpr auto set = set_export<Target, export_of>;
  static const std::string driver_help =
      "ardupilot/px4: the autopilot driver whose frame to write for: " + report::driver_names();
  static const std::string orient_help =
      "ardupilot/px4: the rotation, " + report::orientation_rule() +
      ", the format's own (COMPASS_ORIENT / CAL_MAG0_ROT; internal: the board's "
      "AHRS_ORIENTATION / SENS_BOARD_ROT, set on the vehicle, which changes no px4 value)";
  return {
      {{"driver", "D", driver_default, driver_help}, [](Target& o, V v) { set(o, "driver", v); }},
      {{"external", "", "internal", "ardupilot/px4: the compass is external"},
       [](Target& o, V) { set(o, "external", "true"); }},
      {{"orient", "N", "0", orient_help}, [](Target& o, V v) { set(o, "orient", v); }},
  };
}

// The same options as magcald's query parameters ("&driver=..&external=..&orient=.."), to
// append to a `?format=` query: none for a format that takes none (magcald refuses them there).
// The driver is left out when unset: the daemon then takes the result's chip, as `magcal fit`
// does.
inline std::string export_query(report::ExportFormat format, const report::ExportOptions& options) {
  if (!report::export_takes_options(format)) return {};
  std::string query;
  if (options.driver) query += std::string("&driver=") + report::to_string(*options.driver);
  query += std::string("&external=") + (options.external ? "true" : "false");
  query += "&orient=" + std::to_string(options.orient);
  return query;
}

// Why options given on the command line mean nothing to `format` (the c export is in the
// datasheet's axes; nullopt: no export), or empty; an option at its default is not told from one
// left out.
inline std::string unused_export_options(std::optional<report::ExportFormat> format,
                                         const report::ExportOptions& options) {
  if (format && report::export_takes_options(*format)) return {};
  std::vector<std::string> given;
  if (options.driver) given.emplace_back("--driver");
  if (options.external) given.emplace_back("--external");
  if (options.orient != 0) given.emplace_back("--orient");
  if (given.empty()) return {};
  std::string names;
  for (const std::string& name : given) names += (names.empty() ? "" : ", ") + name;
  return names + (given.size() == 1 ? " applies" : " apply") + " only to the " +
         report::export_formats_taking_options() + " exports, " +
         (format ? std::string("not to ") + report::to_string(*format)
                 : "and no --export is given");
}

}  // namespace magcal::programs
