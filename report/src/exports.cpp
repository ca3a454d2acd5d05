// Exports of a stored result JSON: firmware C initialisers and autopilot parameters, each in
// the frame and units its target applies them in.
//
// What the autopilots do with a reading (read from their sources):
// - ArduPilot. The driver changes the datasheet axes and scales to milligauss:
//   AP_Compass_HMC5843::_read_sample gives (-x, y, -z) at 1000/1090 mG per count (it sets the
//   chip to 1.3 Ga itself), AP_Compass_QMC5883L::timer gives (-x, y, -z) at 1000/3000 mG per count
//   (8 G range); both then rotate by ROTATION_YAW_90 when the compass is external.
//   AP_Compass_Backend::rotate_field (from accumulate_sample) then rotates by the board's
//   MAG_BOARD_ORIENTATION (ROTATION_NONE unless a board defines it), by state.rotation, the
//   rotation the backend was probed with (set_rotation in the driver's init), and last by
//   COMPASS_ORIENT (external) or AHRS_ORIENTATION (internal); only then correct_field:
//   `mag += offsets; mag *= scale_factor (COMPASS_SCALE); mag = mat * mag;` with
//   mat = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]].
//   Compass::_probe_external_i2c_compasses probes an external HMC5843 with ROTATION_ROLL_180 and
//   a QMC5883L with HAL_COMPASS_QMC5883L_ORIENTATION_EXTERNAL (ROTATION_ROLL_180 unless the
//   board's hwdef defines it). An internal compass is probed by the board (HAL_MAG_PROBE_LIST
//   from its hwdef COMPASS lines, or a board-type case): this file cannot know that rotation and
//   takes ROTATION_NONE. So in the rotated frame T m: field = M (T m + OFS) with OFS = -T b (mG),
//   M = T A T^T. CompassCalibrator fits the samples publish_raw_field hands it, the same T m.
//   AP_Compass_HMC5843::read passes its per-axis positive-bias self-test gain (_scaling, from
//   _calibrate; 1 when the self-test fails) to drain_accumulated_samples, which multiplies the
//   already corrected field by it. The calibrator never sees that gain, so DIA/ODI hold the
//   same soft iron as ArduPilot's own calibration would, and the field the EKF gets is that
//   gain times the one the file describes, as it is after an onboard calibration.
//   CompassCalibrator::fit_acceptable() accepts DIA in (0.2, 5), |ODI| < 1, each OFS axis below
//   COMPASS_OFFS_MAX (default 1800 mG) and a field radius in (150, 950) mG; AP_Arming's
//   compass_checks then refuses to arm when the offset vector's length is beyond
//   COMPASS_OFFS_MAX ("Compass offsets too high"); COMPASS_SCALE is only applied within
//   0.85..1.4, so 1 is written over any leftover value.
// - PX4. The driver remaps and publishes gauss: HMC5883::collect gives (-y, x, z) for an
//   external and (y, -x, z) for an internal sensor at its default 1.9 Ga (1/820 G per count);
//   QMC5883L::RunImpl gives (x, -y, -z) at +-2 G (1/12000 G per count). PX4Magnetometer::update
//   then rotates by the driver's start option -R (hmc5883_main, qmc5883l_main; default
//   ROTATION_NONE, which this file takes: a board whose rc script starts the driver with -R N
//   publishes in a frame rotated by N, and this file does not fit it).
//   calibration::Magnetometer::Correct applies `_rotation * (_scale * (data - _offset))`:
//   the correction works in the driver's frame D m, the rotation (CAL_MAG0_ROT for an external
//   sensor; SENS_BOARD_ROT for an internal one, whose CAL_MAG0_ROT PX4 forces to -1) after it.
//   So OFF = D b (gauss), S = D A D^T.
// Here A = K_sym * field_radius / target_field: the symmetric soft-iron matrix, scaled so the
// field keeps its magnitude as both calibrators do (they fit a radius), and b the hard iron, in
// datasheet axes and physical units.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <initializer_list>
#include <limits>
#include <optional>
#include <string>
#include <string_view>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include "magcal/chip_source.hpp"
#include "magcal/cli/text.hpp"
#include "magcal/enum_names.hpp"
#include "magcal/report/report.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

const json& member(const json& object, const char* key, const std::string& where) {
  if (!object.is_object() || !object.contains(key)) {
    throw std::invalid_argument("result JSON has no '" + where + key + "'");
  }
  return object.at(key);
}

double number_at(const json& value, const std::string& name) {
  if (!value.is_number())
    throw std::invalid_argument("result JSON: '" + name + "' is not a number");
  const double number = value.get<double>();
  if (!std::isfinite(number)) {
    throw std::invalid_argument("result JSON: '" + name + "' is not finite");
  }
  return number;
}

Eigen::Vector3d vector_at(const json& value, const std::string& name) {
  if (!value.is_array() || value.size() != 3) {
    throw std::invalid_argument("result JSON: '" + name + "' is not an array of 3 numbers");
  }
  Eigen::Vector3d out;
  for (std::size_t i = 0; i < 3; ++i) {
    out[static_cast<Eigen::Index>(i)] = number_at(value[i], name + "[" + std::to_string(i) + "]");
  }
  return out;
}

Eigen::Matrix3d matrix_at(const json& value, const std::string& name) {
  if (!value.is_array() || value.size() != 3) {
    throw std::invalid_argument("result JSON: '" + name + "' is not a 3x3 array");
  }
  Eigen::Matrix3d out;
  for (std::size_t r = 0; r < 3; ++r) {
    out.row(static_cast<Eigen::Index>(r)) =
        vector_at(value[r], name + "[" + std::to_string(r) + "]").transpose();
  }
  return out;
}

// What the exports read from a result JSON.
struct StoredCalibration {
  Eigen::Matrix3d K;
  Eigen::Vector3d b;           // input units
  double field_radius = 0;     // input units
  double target_field = 1;     // |K (m - b)| is fitted to this
  std::string model = "full";  // for comments only
  std::string form = "symmetric";
  Units units = Units::unknown;
};

StoredCalibration read_calibration(const json& result) {
  const json& calibration = member(result, "calibration", "");
  StoredCalibration out;
  out.K = matrix_at(member(calibration, "K", "calibration."), "calibration.K");
  out.b = vector_at(member(calibration, "b", "calibration."), "calibration.b");
  out.field_radius =
      number_at(member(calibration, "field_radius", "calibration."), "calibration.field_radius");
  if (out.field_radius <= 0) {
    throw std::invalid_argument("result JSON: 'calibration.field_radius' is not positive");
  }
  if (calibration.contains("target_field")) {
    out.target_field = number_at(calibration.at("target_field"), "calibration.target_field");
    if (out.target_field <= 0) {
      throw std::invalid_argument("result JSON: 'calibration.target_field' is not positive");
    }
  }
  if (calibration.contains("model") && calibration.at("model").is_string()) {
    out.model = calibration.at("model").get<std::string>();
  }
  if (calibration.contains("form") && calibration.at("form").is_string()) {
    out.form = calibration.at("form").get<std::string>();
  }
  if (result.contains("units") && result.at("units").is_string()) {
    out.units = parse_units(result.at("units").get<std::string>()).value_or(Units::unknown);
  }
  if (!(out.K.determinant() > 0) && !(out.K.determinant() < 0)) {
    throw std::invalid_argument("result JSON: 'calibration.K' is singular");
  }
  return out;
}

// Shortest text that reads back as the same float (9 significant digits), always with a '.'
// or an exponent so it is also a valid C floating literal.
std::string number_text(double value) {
  char buffer[40];
  std::snprintf(buffer, sizeof buffer, "%.9g", value);
  std::string text = buffer;
  if (text == "-0") text = "0";
  if (text.find_first_of(".e") == std::string::npos) text += ".0";
  return text;
}

std::string unit_phrase(Units units) {
  switch (units) {
    case Units::counts:
      return "raw counts";
    case Units::microtesla:
      return "uT";
    case Units::gauss:
      return "gauss";
    case Units::milligauss:
      return "mG";
    case Units::unknown:
      return "the input's units, not given";
  }
  return "the input's units";
}

// Text from a result JSON made safe inside a comment: a label or a by-id name is anyone's text,
// and a newline or "*/" in it would end the comment and put the rest into the program.
std::string comment_text(const json& value) {
  if (!value.is_string()) return {};
  std::string out;
  for (const char c : value.get<std::string>()) {
    const auto u = static_cast<unsigned char>(c);
    const bool printable = u >= 0x20 && u != 0x7f;
    if (c == '/' && !out.empty() && out.back() == '*') out += ' ';
    out += printable ? c : '?';
  }
  return out;
}

// What the chip line adds about who named the chip (the result's "chip_source"), so an
// autopilot's file says whether its frame was the device's word, the operator's or a guess.
// `frame_from_chip`: the export's frame follows the chip (no driver option, a frame that differs
// between drivers).
std::string chip_source_note(const json& result, bool frame_from_chip) {
  const auto found = result.find("chip_source");
  if (found == result.end() || !found->is_string()) return {};
  const auto source = parse_chip_source(found->get<std::string>());
  if (!source) return {};
  switch (*source) {
    case ChipSource::device:
      return " (identified by the device)";
    case ChipSource::configured:
      return " (configured: the device did not identify it)";
    case ChipSource::unrecorded:
      return std::string(" (configured or default: not recorded") +
             (frame_from_chip ? "; the frame may be wrong)" : ")");
    case ChipSource::fallback:
      return std::string(" (default: the device did not identify it") +
             (frame_from_chip ? "; the frame may be wrong)" : ")");
  }
  return {};
}

// Where the calibration came from, when the result says: the session, the unit's label, the
// chip and who named it, and the bridge (the daemon's results carry them; a `magcal fit` result
// has the chip of its file's "# chip:" line).
std::string provenance_comment(const json& result, const char* prefix, bool frame_from_chip) {
  std::string out;
  const auto line = [&](const std::string& text) { out += std::string(prefix) + text + "\n"; };
  if (result.contains("session_id")) line("session: " + comment_text(result["session_id"]));
  if (result.contains("label")) line("label: " + comment_text(result["label"]));
  if (result.contains("chip"))
    line("chip: " + comment_text(result["chip"]) + chip_source_note(result, frame_from_chip));
  const auto found = result.find("bridge");
  if (found == result.end() || !found->is_object()) return out;
  const json& bridge = *found;
  std::string text = comment_text(bridge.value("path", json())) + " (" +
                     comment_text(bridge.value("kind", json())) + ")";
  if (bridge.contains("by_id") && bridge["by_id"].is_string())
    text += ", by-id " + comment_text(bridge["by_id"]);
  line("bridge: " + text);
  if (bridge.contains("usb") && bridge["usb"].is_object()) {
    const json& usb = bridge["usb"];
    line("usb: " + comment_text(usb.value("vendor_id", json())) + ":" +
         comment_text(usb.value("product_id", json())) + " serial " +
         (usb.value("serial", json()).is_string() ? comment_text(usb["serial"])
                                                  : std::string("(none)")) +
         (usb.value("product", json()).is_string() ? ", " + comment_text(usb["product"])
                                                   : std::string()));
  } else if (bridge.contains("note") && bridge["note"].is_string()) {
    line("usb: none (" + comment_text(bridge["note"]) + ")");
  }
  return out;
}

// A check's value or limit in a comment: a number as short as it reads, else its JSON.
std::string check_text(const json& value) {
  if (value.is_number()) {
    char buffer[40];
    std::snprintf(buffer, sizeof buffer, "%.6g", value.get<double>());
    return buffer;
  }
  return comment_text(json(value.dump()));
}

// The result's acceptance when limits judged it (a good verdict can still fail them, and the
// file may be read without the result): pass, or FAIL with each failing check beside its limit.
std::string acceptance_comment(const json& result, const char* prefix) {
  const auto found = result.find("acceptance");
  if (found == result.end() || !found->is_object() || !found->contains("pass") ||
      !(*found)["pass"].is_boolean())
    return {};
  const json& acceptance = *found;
  const json checks = acceptance.value("checks", json::array());
  if (acceptance["pass"].get<bool>()) {
    const std::size_t count = checks.is_array() ? checks.size() : 0;
    return std::string(prefix) + "acceptance: pass (" + std::to_string(count) +
           (count == 1 ? " check)\n" : " checks)\n");
  }
  std::string failing;
  if (checks.is_array()) {
    for (const json& check : checks) {
      if (!check.is_object() || check.value("pass", false)) continue;
      if (!failing.empty()) failing += ", ";
      failing += comment_text(check.value("name", json("?"))) + " " +
                 check_text(check.value("value", json())) + " (limit " +
                 check_text(check.value("limit", json())) + ")";
    }
  }
  return std::string(prefix) + "acceptance: FAIL" + (failing.empty() ? "" : ": " + failing) + "\n";
}

std::string header_comment(const StoredCalibration& cal, const json& result, const char* prefix,
                           bool frame_from_chip = false) {
  std::string out;
  std::string version = "unknown";
  if (result.contains("magcal_version") && result.at("magcal_version").is_string()) {
    version = result.at("magcal_version").get<std::string>();
  }
  out += std::string(prefix) + "magcal " + version + " calibration: model " + cal.model +
         ", form " + cal.form + ", input units " + to_string(cal.units) + "\n";
  if (result.contains("quality") && result.at("quality").contains("verdict") &&
      result.at("quality").at("verdict").is_string()) {
    out += std::string(prefix) +
           "verdict: " + result.at("quality").at("verdict").get<std::string>() + "\n";
  }
  out += acceptance_comment(result, prefix);
  out += provenance_comment(result, prefix, frame_from_chip);
  return out;
}

// Each autopilot's rotation enum, one row per value and autopilot: its name and its roll, pitch
// and yaw in degrees. ArduPilot: AP_Math/rotations.h (enum Rotation, 0..43; what
// Vector3::rotate in AP_Math/vector3.cpp does for each is the rotation by the named angles,
// ROTATION_ROLL_90_PITCH_68_YAW_293 by 68.8 and 293.3). PX4: lib/conversion/rotation.h (enum
// Rotation and rot_lookup, 0..47; get_rot_matrix takes rot_lookup's whole degrees, so its 38 is
// 68 and 293). They agree up to 40 but on 38 and number different rotations from 41.
struct RotationRow {
  bool ardupilot, px4;
  int value;
  const char* name;
  double roll, pitch, yaw;
};
constexpr RotationRow kRotations[] = {
    {true, true, 0, "ROTATION_NONE", 0, 0, 0},
    {true, true, 1, "ROTATION_YAW_45", 0, 0, 45},
    {true, true, 2, "ROTATION_YAW_90", 0, 0, 90},
    {true, true, 3, "ROTATION_YAW_135", 0, 0, 135},
    {true, true, 4, "ROTATION_YAW_180", 0, 0, 180},
    {true, true, 5, "ROTATION_YAW_225", 0, 0, 225},
    {true, true, 6, "ROTATION_YAW_270", 0, 0, 270},
    {true, true, 7, "ROTATION_YAW_315", 0, 0, 315},
    {true, true, 8, "ROTATION_ROLL_180", 180, 0, 0},
    {true, true, 9, "ROTATION_ROLL_180_YAW_45", 180, 0, 45},
    {true, true, 10, "ROTATION_ROLL_180_YAW_90", 180, 0, 90},
    {true, true, 11, "ROTATION_ROLL_180_YAW_135", 180, 0, 135},
    {true, true, 12, "ROTATION_PITCH_180", 0, 180, 0},
    {true, true, 13, "ROTATION_ROLL_180_YAW_225", 180, 0, 225},
    {true, true, 14, "ROTATION_ROLL_180_YAW_270", 180, 0, 270},
    {true, true, 15, "ROTATION_ROLL_180_YAW_315", 180, 0, 315},
    {true, true, 16, "ROTATION_ROLL_90", 90, 0, 0},
    {true, true, 17, "ROTATION_ROLL_90_YAW_45", 90, 0, 45},
    {true, true, 18, "ROTATION_ROLL_90_YAW_90", 90, 0, 90},
    {true, true, 19, "ROTATION_ROLL_90_YAW_135", 90, 0, 135},
    {true, true, 20, "ROTATION_ROLL_270", 270, 0, 0},
    {true, true, 21, "ROTATION_ROLL_270_YAW_45", 270, 0, 45},
    {true, true, 22, "ROTATION_ROLL_270_YAW_90", 270, 0, 90},
    {true, true, 23, "ROTATION_ROLL_270_YAW_135", 270, 0, 135},
    {true, true, 24, "ROTATION_PITCH_90", 0, 90, 0},
    {true, true, 25, "ROTATION_PITCH_270", 0, 270, 0},
    {true, true, 26, "ROTATION_PITCH_180_YAW_90", 0, 180, 90},
    {true, true, 27, "ROTATION_PITCH_180_YAW_270", 0, 180, 270},
    {true, true, 28, "ROTATION_ROLL_90_PITCH_90", 90, 90, 0},
    {true, true, 29, "ROTATION_ROLL_180_PITCH_90", 180, 90, 0},
    {true, true, 30, "ROTATION_ROLL_270_PITCH_90", 270, 90, 0},
    {true, true, 31, "ROTATION_ROLL_90_PITCH_180", 90, 180, 0},
    {true, true, 32, "ROTATION_ROLL_270_PITCH_180", 270, 180, 0},
    {true, true, 33, "ROTATION_ROLL_90_PITCH_270", 90, 270, 0},
    {true, true, 34, "ROTATION_ROLL_180_PITCH_270", 180, 270, 0},
    {true, true, 35, "ROTATION_ROLL_270_PITCH_270", 270, 270, 0},
    {true, true, 36, "ROTATION_ROLL_90_PITCH_180_YAW_90", 90, 180, 90},
    {true, true, 37, "ROTATION_ROLL_90_YAW_270", 90, 0, 270},
    {true, false, 38, "ROTATION_ROLL_90_PITCH_68_YAW_293", 90, 68.8, 293.3},
    {false, true, 38, "ROTATION_ROLL_90_PITCH_68_YAW_293", 90, 68, 293},
    {true, true, 39, "ROTATION_PITCH_315", 0, 315, 0},
    {true, true, 40, "ROTATION_ROLL_90_PITCH_315", 90, 315, 0},
    {true, false, 41, "ROTATION_PITCH_7", 0, 7, 0},
    {true, false, 42, "ROTATION_ROLL_45", 45, 0, 0},
    {true, false, 43, "ROTATION_ROLL_315", 315, 0, 0},
    {false, true, 41, "ROTATION_ROLL_270_YAW_180", 270, 0, 180},
    {false, true, 42, "ROTATION_ROLL_270_YAW_270", 270, 0, 270},
    {false, true, 43, "ROTATION_PITCH_90_YAW_180", 0, 90, 180},
    {false, true, 44, "ROTATION_PITCH_9_YAW_180", 0, 9, 180},
    {false, true, 45, "ROTATION_PITCH_45", 0, 45, 0},
    {false, true, 46, "ROTATION_ROLL_270_YAW_225", 270, 0, 225},
    {false, true, 47, "ROTATION_ROLL_270_YAW_315", 270, 0, 315},
};

bool row_of(const RotationRow& row, ExportFormat format) {
  return format == ExportFormat::ardupilot ? row.ardupilot : format == ExportFormat::px4 && row.px4;
}

const RotationRow* rotation_row(ExportFormat format, int orient) {
  for (const RotationRow& row : kRotations)
    if (row.value == orient && row_of(row, format)) return &row;
  return nullptr;
}

int max_rotation(ExportFormat format) {
  int most = -1;
  for (const RotationRow& row : kRotations)
    if (row_of(row, format)) most = std::max(most, row.value);
  return most;
}

// R = Rz(yaw) Ry(pitch) Rx(roll), as ArduPilot's Matrix3::from_euler and PX4's Dcm(Eulerf).
Eigen::Matrix3d euler_matrix(const RotationRow& e) {
  constexpr double kDegree = 3.14159265358979323846 / 180;
  const auto exact = [](double v) { return std::abs(v) < 1e-15 ? 0.0 : v; };  // no -0, no 6e-17
  const Eigen::Matrix3d r = (Eigen::AngleAxisd(e.yaw * kDegree, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(e.pitch * kDegree, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(e.roll * kDegree, Eigen::Vector3d::UnitX()))
                                .toRotationMatrix();
  return r.unaryExpr(exact);
}

// ArduPilot's rotation `orient` (the probe and driver turns, COMPASS_ORIENT); checked before.
Eigen::Matrix3d rotation_matrix(int orient) {
  const RotationRow* row = rotation_row(ExportFormat::ardupilot, orient);
  if (!row) throw std::logic_error("orient " + std::to_string(orient) + " was not checked");
  return euler_matrix(*row);
}

Eigen::Matrix3d axes(std::initializer_list<double> rows) {
  Eigen::Matrix3d m;
  auto it = rows.begin();
  for (Eigen::Index r = 0; r < 3; ++r)
    for (Eigen::Index c = 0; c < 3; ++c) m(r, c) = *it++;
  return m;
}

// An ArduPilot Rotation value with the name its source spells it by, for the file's comment.
struct NamedRotation {
  int value;
  const char* name;
};

// One row per autopilot driver: its axis change of the datasheet axes, the gain it sets, the
// rotations ArduPilot adds for an external compass, and the sources they are read from (the
// file's top comment).
struct DriverFacts {
  Driver driver;
  const char* name;
  Eigen::Matrix3d ardupilot_axes;          // (-x, y, -z) for both chips
  const char* ardupilot_range;             // the gain the ArduPilot driver sets
  NamedRotation ardupilot_external_turn;   // the driver's own `if (is_external) rotate`
  NamedRotation ardupilot_external_probe;  // Compass::_probe_external_i2c_compasses
  Eigen::Matrix3d px4_external;            // HMC5883::collect external / QMC5883L::RunImpl
  Eigen::Matrix3d px4_internal;
  const char* px4_range;
};

const std::array<DriverFacts, 2>& driver_table() {
  static const std::array<DriverFacts, 2> table = {{
      {Driver::hmc5883l,
       "hmc5883l",
       axes({-1, 0, 0, 0, 1, 0, 0, 0, -1}),
       "1.3 Ga, 1090 LSB/G (1000/1090 mG per count)",
       {2, "ROTATION_YAW_90"},
       {8, "ROTATION_ROLL_180"},
       axes({0, -1, 0, 1, 0, 0, 0, 0, 1}),
       axes({0, 1, 0, -1, 0, 0, 0, 0, 1}),
       "1.9 Ga, 820 LSB/G (1/820 G per count)"},
      {Driver::qmc5883l,
       "qmc5883l",
       axes({-1, 0, 0, 0, 1, 0, 0, 0, -1}),
       "8 G, 3000 LSB/G (1000/3000 mG per count)",
       {2, "ROTATION_YAW_90"},
       {8, "HAL_COMPASS_QMC5883L_ORIENTATION_EXTERNAL, by default ROTATION_ROLL_180"},
       axes({1, 0, 0, 0, -1, 0, 0, 0, -1}),
       axes({1, 0, 0, 0, -1, 0, 0, 0, -1}),
       "2 G, 12000 LSB/G (1/12000 G per count)"},
  }};
  return table;
}

const DriverFacts& facts(Driver driver) {
  for (const DriverFacts& row : driver_table())
    if (row.driver == driver) return row;
  return driver_table()[0];
}

// Datasheet axes -> the frame rotate_field leaves before COMPASS_ORIENT / AHRS_ORIENTATION:
// driver axes, then for an external compass the driver's YAW_90 and the probe's rotation. An
// internal compass's probe rotation is the board's; ROTATION_NONE is assumed.
Eigen::Matrix3d ardupilot_sensor_frame(const DriverFacts& f, bool external) {
  if (!external) return f.ardupilot_axes;
  return rotation_matrix(f.ardupilot_external_probe.value) *
         rotation_matrix(f.ardupilot_external_turn.value) * f.ardupilot_axes;
}

// ArduPilot's acceptance limits (CompassCalibrator::fit_acceptable, Compass OFFS_MAX default).
constexpr double kArduPilotDiagMin = 0.2;
constexpr double kArduPilotDiagMax = 5.0;
constexpr double kArduPilotOffdiagMax = 1.0;  // "absolute of sine/cosine output cannot be > 1"
// AP_COMPASS_OFFSETS_MAX_DEFAULT: fit_acceptable holds each axis below it, and AP_Arming's
// compass_checks the vector's length (`offsets.length() > _compass.get_offsets_max()`), so
// three axes of 1050 mG pass the first and fail the second.
constexpr double kArduPilotOffsetMaxMg = 1800;
constexpr double kArduPilotRadiusMinMg = 150;  // FIELD_RADIUS_MIN: "Earth's ... 250-850 mG"
constexpr double kArduPilotRadiusMaxMg = 950;  // FIELD_RADIUS_MAX

// A calibration in datasheet axes and one physical unit, ready for an autopilot.
struct PhysicalCalibration {
  Eigen::Vector3d b;             // hard iron, target unit
  Eigen::Matrix3d A;             // symmetric, unitless: field = A (m - b), |field| ~ field_radius
  double field_radius = 0;       // target unit
  double form_rotation_deg = 0;  // rotation an upper-triangular K carries (dropped here)
};

// How a result gets a field unit, by who asked for its export. magcald cannot refit a session
// stored in counts in uT (POST /fit: 409 UNITS_UNAVAILABLE), so its advice is a new session;
// ascii lines carry no gain and stay in --input-units.
struct UnitsAdviceRow {
  ExportCaller caller;
  const char* advice;
};
constexpr UnitsAdviceRow kUnitsAdvice[] = {
    {ExportCaller::fit_command,
     "fit samples in uT, gauss or mG (`magcal fit --units` names their unit; magcald converts "
     "binary frames by their gain)"},
    {ExportCaller::daemon,
     "record a new session under magcald's `--units uT`, which converts binary frames by their "
     "gain (ascii lines: `--input-units`, the unit they carry); a session stored in counts "
     "cannot be refit in uT"},
};

const char* units_advice(ExportCaller caller) {
  for (const UnitsAdviceRow& row : kUnitsAdvice)
    if (row.caller == caller) return row.advice;
  return kUnitsAdvice[0].advice;
}

PhysicalCalibration physical(const StoredCalibration& cal, Unit target, const char* who,
                             ExportCaller caller) {
  const std::optional<double> factor = conversion_factor(cal.units, target);
  if (!factor || !is_physical(cal.units)) {
    throw ExportRefused(ExportRefusal::units_not_physical,
                        result_units_phrase(cal.units) + "; " + who + " needs a field in " +
                            to_string(target) + ": " + units_advice(caller));
  }
  PhysicalCalibration out;
  const Eigen::Matrix3d k_sym = symmetric_soft_iron(cal.K);
  out.b = cal.b * *factor;
  out.A = k_sym * (cal.field_radius / cal.target_field);
  out.field_radius = cal.field_radius * *factor;
  // K = Q K_sym: Q is the rotation the upper form adds; its angle from trace(Q) = 1 + 2 cos.
  const Eigen::Matrix3d q = cal.K * k_sym.inverse();
  const double cosine = std::clamp((q.trace() - 1) / 2, -1.0, 1.0);
  out.form_rotation_deg = std::acos(cosine) * 180 / 3.14159265358979323846;
  return out;
}

Driver driver_for(const ExportOptions& options, const json& result) {
  if (options.driver) return *options.driver;
  if (result.contains("chip") && result.at("chip").is_string()) {
    if (auto chip = parse_driver(result.at("chip").get<std::string>())) return *chip;
  }
  return kDefaultDriver;
}

std::string form_note(const StoredCalibration& cal, const PhysicalCalibration& p,
                      const char* prefix) {
  if (cal.form != "upper") return {};
  return std::string(prefix) + "form upper: K = Q K_sym carries a rotation of " +
         number_text(std::round(p.form_rotation_deg * 1000) / 1000) + " deg that\n" + prefix +
         "an autopilot's symmetric matrix cannot hold. This file uses K_sym (the same\n" + prefix +
         "ellipsoid), so its field differs from the C export's by that rotation.\n";
}

std::string render_c(const StoredCalibration& cal, const json& result) {
  std::string out = "/*\n";
  out += header_comment(cal, result, " * ");
  // K carries the input's unit: the same field fitted in gauss and in uT gives K 100 x apart.
  out += " * Units: mag_b and m in " + unit_phrase(cal.units) + "; mag_K per that unit (|c| ~ " +
         number_text(cal.target_field) + ").\n * Axes: the chip's datasheet axes.\n";
  out += " * Form " + cal.form +
         (cal.form == "upper" ? " (upper-triangular K: it also rotates the field; the autopilot\n"
                                " * exports use the symmetric K of the same ellipsoid instead).\n"
                              : " (symmetric K: adds no rotation).\n");
  out += " * Apply to a raw sample m:  c = K (m - b), that is\n";
  out += " *   c[i] = sum over j of mag_K[i][j] * (m[j] - mag_b[j])\n";
  out += " * |c| is about " + number_text(cal.target_field) +
         " where the field is as strong as at the calibration site\n * (fitted field radius " +
         number_text(cal.field_radius) + ", " + unit_phrase(cal.units) + ").\n";
  if (!is_physical(cal.units)) {
    out += " * mag_b is in " + unit_phrase(cal.units) +
           ": recalibrate if the sensor's gain setting changes.\n";
  }
  out += " */\n";
  // A C float holds magnitudes up to FLT_MAX; a bigger literal is not a float at all. Checked
  // in reading order, before anything is printed.
  const auto check = [](double value, const std::string& name) {
    if (!(std::abs(value) <= static_cast<double>(std::numeric_limits<float>::max()))) {
      throw ExportRefused(
          ExportRefusal::not_a_float,
          name + " = " + number_text(value) + " is beyond what a C float holds (3.4e38)");
    }
  };
  for (Eigen::Index i = 0; i < 3; ++i) check(cal.b[i], "b[" + std::to_string(i) + "]");
  for (Eigen::Index r = 0; r < 3; ++r)
    for (Eigen::Index c = 0; c < 3; ++c)
      check(cal.K(r, c), "K[" + std::to_string(r) + "][" + std::to_string(c) + "]");
  const auto literal = [](double value) { return number_text(value) + "f"; };
  out += "const float mag_b[3] = {" + literal(cal.b[0]) + ", " + literal(cal.b[1]) + ", " +
         literal(cal.b[2]) + "};\n";
  out += "const float mag_K[3][3] = {\n";
  for (Eigen::Index r = 0; r < 3; ++r) {
    out += "    {" + literal(cal.K(r, 0)) + ", " + literal(cal.K(r, 1)) + ", " +
           literal(cal.K(r, 2)) + "},\n";
  }
  out += "};\n";
  return out;
}

std::string param_line_ardupilot(const char* name, double value) {
  return std::string(name) + "," + number_text(value) + "\n";
}

// A field far from Earth's is most often samples fitted in the wrong unit (counts taken as uT:
// 10 x; uT as gauss: 100 x), which scales the offsets alike: so each export checks the field
// before its other limits, and both ask the same question. `range`: the target's, with its
// source; `unit`: its symbol.
ExportRefused field_refused(ExportRefusal refusal, double radius, const char* unit,
                            const std::string& range) {
  return ExportRefused(refusal, "the field radius " + number_text(radius) + " " + unit +
                                    " is outside " + range + ": are the samples' units right?");
}

void check_ardupilot_limits(const Eigen::Vector3d& ofs, const Eigen::Matrix3d& m,
                            double radius_mg) {
  if (!(radius_mg > kArduPilotRadiusMinMg && radius_mg < kArduPilotRadiusMaxMg))
    throw field_refused(ExportRefusal::ardupilot_limits, radius_mg, "mG",
                        "ArduPilot's 150..950 mG (CompassCalibrator FIELD_RADIUS_MIN/MAX)");
  const char* axis[] = {"X", "Y", "Z"};
  for (Eigen::Index i = 0; i < 3; ++i) {
    if (!(m(i, i) > kArduPilotDiagMin && m(i, i) < kArduPilotDiagMax))
      throw ExportRefused(ExportRefusal::ardupilot_limits,
                          std::string("COMPASS_DIA_") + axis[i] + " = " + number_text(m(i, i)) +
                              " is outside ArduPilot's 0.2..5 (CompassCalibrator::fit_acceptable)");
    if (!(std::abs(ofs[i]) < kArduPilotOffsetMaxMg))
      throw ExportRefused(ExportRefusal::ardupilot_limits,
                          std::string("COMPASS_OFS_") + axis[i] + " = " + number_text(ofs[i]) +
                              " mG is beyond COMPASS_OFFS_MAX's default 1800 mG");
  }
  const double odi[] = {m(0, 1), m(0, 2), m(1, 2)};
  for (int i = 0; i < 3; ++i) {
    if (!(std::abs(odi[i]) < kArduPilotOffdiagMax))
      throw ExportRefused(ExportRefusal::ardupilot_limits,
                          std::string("COMPASS_ODI_") + axis[i] + " = " + number_text(odi[i]) +
                              " is not within ArduPilot's |ODI| < 1");
  }
  // Pre-arm: ArduPilot passes a length equal to the limit (`>`).
  if (!(ofs.norm() <= kArduPilotOffsetMaxMg))
    throw ExportRefused(ExportRefusal::ardupilot_limits,
                        "the offset's length |OFS| = " + number_text(ofs.norm()) +
                            " mG is beyond COMPASS_OFFS_MAX's default 1800 mG: ArduPilot's "
                            "pre-arm check refuses to arm (\"Compass offsets too high\", "
                            "AP_Arming::compass_checks)");
}

// ArduPilot's defaults-file loader reads a line with fgets(line, 99) into char line[100]
// (AP_Param::count_defaults_in_file, read_param_defaults_file): a longer line's rest comes as
// a line of its own, parsed as NAME VALUE when it does not start with '#' (an older SD-card
// loader panics on an unknown name). So every comment line is wrapped to at most 97 bytes and
// its newline; a word longer than that (a label without blanks) is cut between two UTF-8
// characters, never inside one, so the file stays UTF-8 and the label reads whole once joined.
constexpr std::size_t kArduPilotLineMax = 97;

// A comment line as lines of at most kArduPilotLineMax bytes, broken at blanks.
void append_wrapped_comment(std::string& out, std::string_view line) {
  constexpr std::string_view kGoOn = "#   ";  // the rest of a broken comment line
  const auto continues_a_character = [](char c) {
    return (static_cast<unsigned char>(c) & 0xC0) == 0x80;  // 10xxxxxx
  };
  std::string_view prefix;
  while (prefix.size() + line.size() > kArduPilotLineMax) {
    const std::size_t room = kArduPilotLineMax - prefix.size();
    std::size_t cut = line.rfind(' ', room);
    if (cut == std::string_view::npos || cut <= 2) {  // not the blank after "#"
      cut = room;
      while (cut > 2 && continues_a_character(line[cut])) --cut;
    }
    ((out += prefix) += line.substr(0, cut)) += '\n';
    line.remove_prefix(cut);
    while (!line.empty() && line.front() == ' ') line.remove_prefix(1);
    prefix = kGoOn;
  }
  ((out += prefix) += line) += '\n';
}

std::string wrapped_for_ardupilot(std::string_view text) {
  std::string out;
  while (!text.empty()) {
    const std::size_t end = std::min(text.find('\n'), text.size());
    const std::string_view line = text.substr(0, end);
    if (line.size() > kArduPilotLineMax && line.front() == '#') {
      append_wrapped_comment(out, line);
    } else {
      (out += line) += '\n';
    }
    text.remove_prefix(std::min(end + 1, text.size()));
  }
  return out;
}

// An internal compass's orientation is the board's, a vehicle parameter neither file sets; both
// name it the same way, with the parameter of their autopilot.
std::string board_orientation(int orient, const char* parameter) {
  return "orientation " + std::to_string(orient) + " (the board's " + parameter + ", not set here)";
}

std::string render_ardupilot(const StoredCalibration& cal, const json& result,
                             const ExportOptions& options) {
  const PhysicalCalibration p = physical(cal, Unit::milligauss, "ArduPilot", options.caller);
  const Driver driver = driver_for(options, result);
  const DriverFacts& f = facts(driver);
  // Datasheet axes -> the frame correct_field works in: the sensor frame, then COMPASS_ORIENT
  // (external) or AHRS_ORIENTATION (internal).
  const Eigen::Matrix3d t =
      rotation_matrix(options.orient) * ardupilot_sensor_frame(f, options.external);
  const Eigen::Vector3d ofs = -(t * p.b);  // ArduPilot adds OFS
  const Eigen::Matrix3d m = t * p.A * t.transpose();
  check_ardupilot_limits(ofs, m, p.field_radius);
  std::string out;
  // '#' starts a comment line of a .param file (AP_Param::parse_param_line skips it).
  out += header_comment(
      cal, result, "# ",
      !options.driver && export_frame_depends_on_driver(ExportFormat::ardupilot, options.external));
  out +=
      "# ArduPilot parameters (Mission Planner .param file, NAME,VALUE) for the first compass;\n";
  out += "# use COMPASS_OFS2_/DIA2_/ODI2_/SCALE2/ORIENT2/EXTERN2 for the second.\n";
  out += std::string("# Frame: the ") + f.name + " driver (" + f.ardupilot_range +
         "),\n# axes (-x, y, -z) of the datasheet's,";
  if (options.external) {
    out += std::string(" external: the driver's ") + f.ardupilot_external_turn.name +
           ",\n# then the rotation Compass::_probe_external_i2c_compasses probes it with, " +
           f.ardupilot_external_probe.name + ",\n# then orientation " +
           std::to_string(options.orient) + " (COMPASS_ORIENT).\n";
    out += "# A board whose hwdef probes this compass with another rotation needs another file.\n";
  } else {
    out += " internal, probed with ROTATION_NONE,\n# then " +
           board_orientation(options.orient, "AHRS_ORIENTATION") + ".\n";
    out +=
        "# A board may probe its internal compass rotated (its hwdef COMPASS lines,\n"
        "# HAL_MAG_PROBE_LIST): then export with orient = that rotation followed by\n"
        "# AHRS_ORIENTATION (probed ROTATION_YAW_270, AHRS_ORIENTATION 0: orient 6).\n";
  }
  out += "# ArduPilot applies field = M (raw + OFS) * COMPASS_SCALE after that rotation, raw in\n";
  out +=
      "# milligauss, M = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]]\n";
  out += "# (AP_Compass_Backend::correct_field). OFS in mG; |field| ~ " +
         number_text(p.field_radius) + " mG.\n";
  if (driver == Driver::hmc5883l) {
    out +=
        "# AP_Compass_HMC5843 then multiplies the corrected field by its self-test gain per\n"
        "# axis (_scaling), as it does after ArduPilot's own calibration: not in these values.\n";
  }
  out += form_note(cal, p, "# ");
  out += param_line_ardupilot("COMPASS_OFS_X", ofs[0]);
  out += param_line_ardupilot("COMPASS_OFS_Y", ofs[1]);
  out += param_line_ardupilot("COMPASS_OFS_Z", ofs[2]);
  out += param_line_ardupilot("COMPASS_DIA_X", m(0, 0));
  out += param_line_ardupilot("COMPASS_DIA_Y", m(1, 1));
  out += param_line_ardupilot("COMPASS_DIA_Z", m(2, 2));
  out += param_line_ardupilot("COMPASS_ODI_X", m(0, 1));
  out += param_line_ardupilot("COMPASS_ODI_Y", m(0, 2));
  out += param_line_ardupilot("COMPASS_ODI_Z", m(1, 2));
  out += "COMPASS_SCALE,1\n";
  out += "COMPASS_EXTERNAL," + std::string(options.external ? "1" : "0") + "\n";
  if (options.external) out += "COMPASS_ORIENT," + std::to_string(options.orient) + "\n";
  return wrapped_for_ardupilot(out);
}

// PX4's own checks of a calibration: its mag calibration warns of saturation beyond an offset of
// 1.3 G on any axis (MAG_MAX_OFFSET_LEN, commander/mag_calibration.cpp, which compares each
// axis despite the name: "the maximum measurement range is ~1.9 Ga, the earth field is
// ~0.6 Ga"), and EKF2 takes a field of 0.45 +- 0.40 G for Earth's
// when it has no World Magnetic Model value (mag_control.cpp), rejecting the magnetometer
// outside it. A calibration beyond either is a unit mistake (the field 100 x off) or a sensor
// PX4 will not use: refused rather than written.
constexpr double kPx4OffsetMaxGauss = 1.3;
constexpr double kPx4FieldMinGauss = 0.05;
constexpr double kPx4FieldMaxGauss = 0.85;

void check_px4_limits(const Eigen::Vector3d& off, double radius_gauss) {
  if (!(radius_gauss >= kPx4FieldMinGauss && radius_gauss <= kPx4FieldMaxGauss))
    throw field_refused(ExportRefusal::px4_limits, radius_gauss, "G",
                        "the 0.05..0.85 G PX4's EKF2 takes for Earth's field");
  const char* axis[] = {"X", "Y", "Z"};
  for (Eigen::Index i = 0; i < 3; ++i) {
    if (!(std::abs(off[i]) <= kPx4OffsetMaxGauss))
      throw ExportRefused(ExportRefusal::px4_limits,
                          std::string("CAL_MAG0_") + axis[i] + "OFF = " + number_text(off[i]) +
                              " G is beyond the 1.3 G past which PX4 warns the "
                              "magnetometer saturates (MAG_MAX_OFFSET_LEN)");
  }
}

std::string param_line_px4(const char* name, double value) {
  return std::string("param set ") + name + " " + number_text(value) + "\n";
}

std::string render_px4(const StoredCalibration& cal, const json& result,
                       const ExportOptions& options) {
  const PhysicalCalibration p = physical(cal, Unit::gauss, "PX4", options.caller);
  const Driver driver = driver_for(options, result);
  const DriverFacts& f = facts(driver);
  // PX4 rotates after correcting: the orientation changes no value (export_options_problem
  // has checked it).
  const Eigen::Matrix3d d = options.external ? f.px4_external : f.px4_internal;
  const Eigen::Vector3d off = d * p.b;  // PX4 subtracts OFF
  const Eigen::Matrix3d s = d * p.A * d.transpose();
  for (Eigen::Index i = 0; i < 3; ++i) {
    if (!(s(i, i) > 0))
      throw ExportRefused(ExportRefusal::px4_limits, "a CAL_MAG0_*SCALE would not be positive");
  }
  check_px4_limits(off, p.field_radius);
  std::string out;
  // '#' starts a comment line of an NSH script, as in PX4's own ROMFS init.d scripts that set
  // parameters the same way.
  out += header_comment(
      cal, result, "# ",
      !options.driver && export_frame_depends_on_driver(ExportFormat::px4, options.external));
  out += "# PX4 parameters for the first magnetometer calibration slot: paste into the PX4 shell\n";
  out += "# (MAVLink console). CAL_MAG0_ID must hold the sensor's device id.\n";
  out += std::string("# Frame: the ") + f.name + " driver's published axes (" + f.px4_range +
         (driver == Driver::hmc5883l
              ? (options.external ? ", external: (-y, x, z)" : ", internal: (y, -x, z)")
              : ", (x, -y, -z)") +
         " of the datasheet's).\n";
  out += "# PX4 applies corrected = R (S (raw - OFF)), raw in gauss, with\n";
  out += "# S = [[XSCALE, XODIAG, YODIAG], [XODIAG, YSCALE, ZODIAG], [YODIAG, ZODIAG, ZSCALE]]\n";
  out +=
      "# and R = CAL_MAG0_ROT " +
      std::string(options.external ? "" : "(internal: SENS_BOARD_ROT; PX4 sets CAL_MAG0_ROT -1) ") +
      "(calibration::Magnetometer::Correct). OFF in gauss; |field| ~ " +
      number_text(p.field_radius) + " G.\n";
  if (!options.external) {
    // PX4 documents SENS_BOARD_ROT as the rotation of the flight controller board relative to
    // the vehicle and CAL_MAGn_ROT as an external compass's (docs.px4.io
    // config/flight_controller_orientation; pixhawk.com/sensor_orientation lists the
    // SENS_BOARD_ROT values, the same numbering as ArduPilot's Rotation for 0..25). R comes
    // after S and OFF, so the orientation changes none of the values: said, as it is ignored.
    out += "# R: " + board_orientation(options.orient, "SENS_BOARD_ROT") +
           ", which changes none\n# of these values: PX4 applies it after S and OFF.\n";
  }
  out += form_note(cal, p, "# ");
  out += param_line_px4("CAL_MAG0_XOFF", off[0]);
  out += param_line_px4("CAL_MAG0_YOFF", off[1]);
  out += param_line_px4("CAL_MAG0_ZOFF", off[2]);
  out += param_line_px4("CAL_MAG0_XSCALE", s(0, 0));
  out += param_line_px4("CAL_MAG0_YSCALE", s(1, 1));
  out += param_line_px4("CAL_MAG0_ZSCALE", s(2, 2));
  out += param_line_px4("CAL_MAG0_XODIAG", s(0, 1));
  out += param_line_px4("CAL_MAG0_YODIAG", s(0, 2));
  out += param_line_px4("CAL_MAG0_ZODIAG", s(1, 2));
  if (options.external) out += "param set CAL_MAG0_ROT " + std::to_string(options.orient) + "\n";
  return out;
}

}  // namespace

const char* to_string(Driver driver) {
  return facts(driver).name;
}

std::optional<Driver> parse_driver(const std::string& text) {
  for (const DriverFacts& row : driver_table())
    if (same_name_any_case(text, row.name)) return row.driver;
  return std::nullopt;
}

std::string driver_names() {
  std::string names;
  for (const DriverFacts& row : driver_table())
    names += (names.empty() ? "" : ", ") + std::string(row.name);
  return names;
}

bool export_frame_depends_on_driver(ExportFormat format, bool external) {
  const auto frame = [format, external](const DriverFacts& row) -> std::optional<Eigen::Matrix3d> {
    if (format == ExportFormat::ardupilot) return ardupilot_sensor_frame(row, external);
    if (format == ExportFormat::px4) return external ? row.px4_external : row.px4_internal;
    return std::nullopt;  // json and c are in the datasheet's axes
  };
  const std::optional<Eigen::Matrix3d> first = frame(driver_table()[0]);
  if (!first) return false;
  return std::any_of(driver_table().begin(), driver_table().end(),
                     [&](const DriverFacts& row) { return *frame(row) != *first; });
}

// The values "external" takes (magcald's ?external=; `--external` sets "true").
constexpr EnumName<bool> kExternalNames[] = {
    {true, "true"}, {false, "false"}, {true, "1"}, {false, "0"}};

bool set_export_option(ExportOptions& options, const std::string& name, const std::string& value) {
  // Blanks around a value are dropped, as around every option value (cli::trim); the messages
  // quote it as given.
  const std::string text = cli::trim(value);
  if (name == "driver") {
    const auto driver = parse_driver(text);
    if (!driver)
      throw std::invalid_argument("driver '" + value + "' is not one of " + driver_names());
    options.driver = driver;
  } else if (name == "external") {
    const auto external = parse_name(kExternalNames, text);
    if (!external) {
      std::string taken;  // every spelling, the aliases too: the error lists what parses
      for (const EnumName<bool>& row : kExternalNames)
        taken += (taken.empty() ? "" : ", ") + std::string(row.name);
      throw std::invalid_argument("external '" + value + "' is not one of " + taken);
    }
    options.external = *external;
  } else if (name == "orient") {
    // At most 3 digits: no sign, nothing std::stoi would wrap. Which values the format's
    // autopilot defines is export_options_problem's check, once the format is known.
    const bool digits = !text.empty() && text.size() <= 3 &&
                        text.find_first_not_of("0123456789") == std::string::npos;
    const int orient = digits ? std::stoi(text) : -1;
    const int most =
        std::max(max_rotation(ExportFormat::ardupilot), max_rotation(ExportFormat::px4));
    if (orient < 0 || orient > most)
      throw std::invalid_argument("orient '" + value + "' is not " + orientation_rule());
    options.orient = orient;
  } else {
    return false;
  }
  return true;
}

std::string orientation_rule() {
  return "an ArduPilot Rotation value 0.." + std::to_string(max_rotation(ExportFormat::ardupilot)) +
         " (AP_Math/rotations.h) or a PX4 one 0.." +
         std::to_string(max_rotation(ExportFormat::px4)) + " (lib/conversion/rotation.h)";
}

std::string export_options_problem(ExportFormat format, const ExportOptions& options) {
  if (!export_takes_options(format) || rotation_row(format, options.orient)) return {};
  const bool ardupilot = format == ExportFormat::ardupilot;
  return "orient " + std::to_string(options.orient) + " is not " +
         (ardupilot ? "an ArduPilot Rotation value (0.." : "a PX4 rotation value (0..") +
         std::to_string(max_rotation(format)) + "); " +
         (ardupilot
              ? "PX4 numbers its rotations up to " + std::to_string(max_rotation(ExportFormat::px4))
              : "ArduPilot numbers its rotations up to " +
                    std::to_string(max_rotation(ExportFormat::ardupilot)));
}

std::optional<AutopilotRotation> autopilot_rotation(ExportFormat format, int orient) {
  const RotationRow* row = rotation_row(format, orient);
  if (!row) return std::nullopt;
  return AutopilotRotation{row->name, euler_matrix(*row)};
}

Eigen::Matrix3d symmetric_soft_iron(const Eigen::Matrix3d& K) {
  // K^T K = A describes the ellipsoid (m - b)^T A (m - b) = 1 whatever the form of K; its
  // principal square root is the one factor of A that adds no rotation.
  const Eigen::Matrix3d a = K.transpose() * K;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(a);
  const Eigen::Vector3d root = eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return eigen.eigenvectors() * root.asDiagonal() * eigen.eigenvectors().transpose();
}

// The format names of ?format= and --format (enum_names.hpp).
constexpr EnumName<ExportFormat> kExportFormatNames[] = {{ExportFormat::json, "json"},
                                                         {ExportFormat::c, "c"},
                                                         {ExportFormat::ardupilot, "ardupilot"},
                                                         {ExportFormat::px4, "px4"}};

const char* to_string(ExportFormat format) {
  return name_of(kExportFormatNames, format, "json");
}

std::optional<ExportFormat> parse_export_format(const std::string& text) {
  return parse_name(kExportFormatNames, text);
}

std::string export_format_names(std::initializer_list<ExportFormat> except) {
  return spellings(kExportFormatNames, except);
}

bool export_takes_options(ExportFormat format) {
  return format == ExportFormat::ardupilot || format == ExportFormat::px4;
}

std::string export_formats_taking_options() {
  std::string names;
  for (const EnumName<ExportFormat>& row : kExportFormatNames)
    if (export_takes_options(row.value))
      names += (names.empty() ? "" : ", ") + std::string(row.name);
  return names;
}

namespace {

// Every export refusal: its code and whether a new rotation can change it. The limits and
// NOT_A_FLOAT judge the fitted values; UNITS_NOT_PHYSICAL judges the daemon's units only.
struct ExportRefusalRow {
  ExportRefusal refusal;
  const char* code;
  bool depends_on_samples;
};
constexpr ExportRefusalRow kExportRefusals[] = {
    {ExportRefusal::ardupilot_limits, "ARDUPILOT_LIMITS", true},
    {ExportRefusal::px4_limits, "PX4_LIMITS", true},
    {ExportRefusal::units_not_physical, "UNITS_NOT_PHYSICAL", false},
    {ExportRefusal::not_a_float, "NOT_A_FLOAT", true},
};

const ExportRefusalRow* export_refusal_row(ExportRefusal refusal) {
  for (const ExportRefusalRow& row : kExportRefusals)
    if (row.refusal == refusal) return &row;
  return nullptr;
}

}  // namespace

const char* to_string(ExportRefusal refusal) {
  const ExportRefusalRow* row = export_refusal_row(refusal);
  return row != nullptr ? row->code : "EXPORT_REFUSED";
}

std::optional<ExportRefusal> parse_export_refusal(const std::string& text) {
  for (const ExportRefusalRow& row : kExportRefusals)
    if (text == row.code) return row.refusal;
  return std::nullopt;
}

bool depends_on_samples(ExportRefusal refusal) {
  const ExportRefusalRow* row = export_refusal_row(refusal);
  return row == nullptr || row->depends_on_samples;
}

std::string export_refusal_names(bool depends) {
  std::string out;
  for (const ExportRefusalRow& row : kExportRefusals)
    if (row.depends_on_samples == depends) out += (out.empty() ? "" : ", ") + std::string(row.code);
  return out;
}

std::string export_refusal_codes() {
  std::string out;
  for (const ExportRefusalRow& row : kExportRefusals)
    out += (out.empty() ? "" : ", ") + std::string(row.code);
  return out;
}

std::string render_export(const nlohmann::json& result_json, ExportFormat format,
                          const ExportOptions& options) {
  if (const std::string why = export_options_problem(format, options); !why.empty())
    throw std::invalid_argument(why);
  const StoredCalibration cal = read_calibration(result_json);
  switch (format) {
    case ExportFormat::json:
      return result_json.dump(2) + "\n";
    case ExportFormat::c:
      return render_c(cal, result_json);
    case ExportFormat::ardupilot:
      return render_ardupilot(cal, result_json, options);
    case ExportFormat::px4:
      return render_px4(cal, result_json, options);
  }
  return result_json.dump(2) + "\n";
}

}  // namespace magcal::report
