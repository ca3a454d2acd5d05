// Turns fit results into what users read: the result JSON (shared by `magcal fit` and the
// daemon's /result) and firmware/autopilot exports. Depends on fit/ and nlohmann-json; no device
// or network I/O. Reading sample files is input/'s job.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <istream>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/chip_source.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::report {

using Units = fit::FitOptions::Units;

// What the reading of a file of samples left out before the fit or the verification saw them,
// written in the JSON's "samples" by result_to_json and verification_to_json alike (0 from
// magcald, whose decoder counts such lines and samples in /status instead).
struct InputCounts {
  std::size_t skipped_lines = 0;  // input lines skipped by --skip-bad
  std::size_t overflow = 0;       // samples at the chip's overflow marker, left out
};
// Writes `counts` into a JSON's "samples" object, as "skipped_lines" and "overflow".
void write_input_counts(nlohmann::json& samples, const InputCounts& counts);

// Extra context that the fit itself does not know.
struct ResultContext {
  InputCounts input;                // input lines skipped, overflow samples not fitted
  Units units = Units::unknown;     // unit of the input samples, written as "units" in the JSON
  std::optional<std::string> chip;  // the chip in the frames ("hmc5883l"...), written as "chip"
  // Who named it (the device, the operator, nobody), written as "chip_source" beside it.
  std::optional<ChipSource> chip_source;
  // The gain code the samples were taken at, written as "gain_code" in a result in counts only
  // (null when not known): K and b in counts are a field only at that gain.
  std::optional<std::uint8_t> gain_code;
};

// The one units vocabulary (magcal/units.hpp): to_string gives "counts", "uT", "gauss", "mG" or
// "unknown", the spelling used in the result JSON; parse_units accepts every alias, any case.
using magcal::to_string;
inline std::optional<Units> parse_units(const std::string& text) {
  return magcal::parse_unit(text);
}

// How a refusal names a result's unit that no field can be had from: "the result is in counts",
// and for unknown (`magcal fit` without --units) "the result's units are not known: give
// --units".
inline std::string result_units_phrase(Units units) {
  if (units == Units::unknown) return "the result's units are not known: give --units";
  return std::string("the result is in ") + to_string(units);
}

// The result JSON documented in README.md ("calibration", "verification", "uncalibrated",
// "noise", "coverage", "samples", "quality"). Contains no NaN/Inf.
nlohmann::json result_to_json(const fit::FitResult& result, const ResultContext& context = {});

// Thrown by result_to_json when a value to be written is NaN or Inf: that is a bug upstream,
// and printing it would hand a user a number that means nothing.
class NonFiniteValueError : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

// The error envelope of every refusal in files and replies, {"error": {"code", "message"}}: the
// same shape web::error_body gives the HTTP layer's own errors (web/API.md).
nlohmann::json error_json(const std::string& code, const std::string& message);
// error_json() for a refusal.
nlohmann::json refusal_to_json(const fit::FitRefusal& refusal);

// The daemon's own 422s of what a fit or a verification takes besides the samples (web/API.md).
// One table (result_json.cpp) gives each its spelling and whether it follows from the samples.
enum class InputRefusal {
  bad_prior,             // the prior's stored result holds no usable calibration
  prior_units,           // the prior was fitted in another unit than this fit
  prior_gain,            // the prior was fitted in counts at another gain than the samples'
  units_mismatch,        // no factor relates the calibration's and the samples' units
  gain_mismatch,         // a calibration in counts at another gain than the samples'
  samples_out_of_range,  // a sample would be infinite in the other unit
  bad_calibration,       // the stored result to verify holds no calibration
};
const char* to_string(InputRefusal refusal);

// Whether another rotation of the unit can change a refusal of a fit, a verification or an
// export (any code above, fit's RefusalCode or ExportRefusal): true for a code none of those
// tables knows, since turning the unit again costs time, never a wrong pass.
bool refusal_depends_on_samples(const std::string& code);
// Every code of those tables that does not depend on the samples, as printed: "INVALID_OPTION,
// BAD_PRIOR, ...".
std::string setup_refusal_names();

enum class ExportFormat { json, c, ardupilot, px4 };
std::optional<ExportFormat> parse_export_format(const std::string& text);
// What parse_export_format (but `except`) takes, as printed: "json, c, ardupilot, px4".
std::string export_format_names(std::initializer_list<ExportFormat> except = {});

const char* to_string(ExportFormat format);

// The autopilot driver whose frame an export is written for (its axis change and gain).
enum class Driver { hmc5883l, qmc5883l };
const char* to_string(Driver driver);
// The table's names only, in any case (same_name_any_case, as units and chips).
std::optional<Driver> parse_driver(const std::string& text);
// What parse_driver takes, as printed: "hmc5883l, qmc5883l".
std::string driver_names();

// The driver an export is written for when neither the options nor the result's "chip" name one.
inline constexpr Driver kDefaultDriver = Driver::hmc5883l;

// Where and how the sensor sits, as the autopilot is told (README.md, "Exports").
// Who asks for an export, so a refusal's advice names what that user can change: the unit of
// `magcal fit`'s samples is its --units (or the file's header); magcald stores a session in its
// --units and cannot refit counts in a field unit.
enum class ExportCaller {
  fit_command,  // `magcal fit --format`
  daemon,       // GET /result?format= (and `magcal run --export`, which prints its refusal)
};

struct ExportOptions {
  ExportCaller caller = ExportCaller::fit_command;
  std::optional<Driver> driver;  // default: the result's "chip", else kDefaultDriver
  bool external = false;         // COMPASS_EXTERNAL / an external PX4 bus
  // The autopilot's rotation enum value (ArduPilot's AP_Math/rotations.h, PX4's
  // lib/conversion/rotation.h: the same up to 40 but 38, then each its own): COMPASS_ORIENT /
  // CAL_MAG0_ROT for an external compass, the board's AHRS_ORIENTATION / SENS_BOARD_ROT for an
  // internal one. export_options_problem says whether the format's autopilot has it.
  int orient = 0;
};

// What set_export_option takes for "orient", as printed: "an ArduPilot Rotation value 0..43
// (AP_Math/rotations.h) or a PX4 one 0..47 (lib/conversion/rotation.h)".
std::string orientation_rule();
// Why `options` do not fit `format` (an orient its autopilot does not define), or empty.
// render_export throws std::invalid_argument with it; callers check first, a usage error.
std::string export_options_problem(ExportFormat format, const ExportOptions& options);

// The rotation `format`'s autopilot names `orient` (ardupilot or px4), as its source defines it:
// the enum's name and the matrix taking sensor axes to the rotated ones. nullopt for a value
// that autopilot does not define, or another format.
struct AutopilotRotation {
  const char* name;  // "ROTATION_ROLL_90_PITCH_315"
  Eigen::Matrix3d matrix;
};
std::optional<AutopilotRotation> autopilot_rotation(ExportFormat format, int orient);

// True when `format` is written in an autopilot's frame, so the export options (driver,
// external, orient) mean something to it; json and c are in the datasheet's axes and take none.
bool export_takes_options(ExportFormat format);
// The formats export_takes_options() is true of, as printed: "ardupilot, px4".
std::string export_formats_taking_options();

// Sets the export option `name` ("driver", "external" or "orient") from its text, as magcald's
// query parameters and `magcal fit`'s options give it ("external": true/false/1/0). Returns
// false when `name` is not an export option; throws std::invalid_argument naming the value and
// what it may be.
bool set_export_option(ExportOptions& options, const std::string& name, const std::string& value);

// Why a target refuses an export: the code of a 422 from the daemon (web/API.md). One table
// (exports.cpp) gives each its spelling and whether it follows from the samples.
enum class ExportRefusal {
  ardupilot_limits,    // ARDUPILOT_LIMITS: the fitted DIA, ODI, offset or field break ArduPilot's
  px4_limits,          // PX4_LIMITS: the fitted offset or field break PX4's
  units_not_physical,  // UNITS_NOT_PHYSICAL: the result is in counts (the daemon's --units)
  not_a_float,         // NOT_A_FLOAT: a fitted value no C float holds
};
const char* to_string(ExportRefusal refusal);
std::optional<ExportRefusal> parse_export_refusal(const std::string& text);
// True when the refusal is about the fitted values, so another rotation of the unit may be
// exported; false when it follows from the setup alone and refuses every rotation alike.
bool depends_on_samples(ExportRefusal refusal);
// The codes whose depends_on_samples() is `depends`, as printed: "UNITS_NOT_PHYSICAL".
std::string export_refusal_names(bool depends);
// Every code, as printed: "ARDUPILOT_LIMITS, PX4_LIMITS, ..." (what web/API.md must list).
std::string export_refusal_codes();

// True when `format` written for one driver differs from the same written for another (px4: the
// drivers publish different axes), so a driver taken by default would be a guess.
bool export_frame_depends_on_driver(ExportFormat format, bool external);

// An export refused because the calibration breaks the target's limits (ArduPilot's DIA, ODI,
// offset and field checks, a value no C float holds, a result in counts for an autopilot):
// 422 from the daemon, exit 1 from `magcal fit`. what() says which limit and the value.

class ExportRefused : public std::runtime_error {
 public:
  ExportRefused(ExportRefusal reason, const std::string& message)
      : std::runtime_error(message), reason_(reason) {}
  ExportRefusal reason() const { return reason_; }
  std::string code() const { return to_string(reason_); }

 private:
  ExportRefusal reason_;
};

// Renders an export from the result JSON (so the daemon can export a stored result).
// Throws std::invalid_argument if the JSON lacks the calibration fields, ExportRefused if the
// calibration cannot be written for the target.
//   json       the result JSON, pretty-printed
//   c          C initialisers float mag_b[3], float mag_K[3][3] in the result's units and form:
//              c = K (m - b), datasheet axes
//   ardupilot  COMPASS_OFS_*, DIA_*, ODI_*, SCALE, ORIENT, EXTERNAL as a Mission Planner .param
//              file, in the frame AP_Compass_Backend::correct_field works in
//   px4        `param set CAL_MAG0_*` lines for the PX4 shell, in the frame the PX4 driver
//              publishes (calibration::Magnetometer::Correct), plus CAL_MAG0_ROT
// Each ends with a newline.
std::string render_export(const nlohmann::json& result_json, ExportFormat format,
                          const ExportOptions& options = {});

// The symmetric positive-definite square root of K^T K: the same ellipsoid as K without the
// rotation an upper-triangular K carries.
Eigen::Matrix3d symmetric_soft_iron(const Eigen::Matrix3d& K);

}  // namespace magcal::report
