// Exports of a stored result JSON: firmware C initialisers and autopilot parameters.
//
// Conventions (read from the autopilots' sources):
// - ArduPilot, libraries/AP_Compass/AP_Compass_Backend.cpp, correct_field(): the driver hands
//   the field in milligauss, then `mag += offsets; mag = mat * mag;` with
//   mat = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]].
//   So field = M (raw + OFS): OFS = -b (in mG) and M symmetric. Its calibrator keeps the
//   field's magnitude (it fits a radius; CompassCalibrator's fit_acceptable() wants DIA within
//   0.2..5), so M is normalised to keep |field| = field_radius rather than 1.
// - PX4, src/lib/sensor_calibration/Magnetometer.hpp Correct() and Magnetometer.cpp
//   ParametersUpdate(): corrected = S (raw - OFF), raw in gauss (msg/SensorMag.msg: "magnetic
//   field ... in Gauss"), S = [[XSCALE, XODIAG, YODIAG], [XODIAG, YSCALE, ZODIAG],
//   [YODIAG, ZODIAG, ZSCALE]]. So OFF = +b (in gauss) and S the same normalised symmetric matrix.
#include <cmath>
#include <cstdio>
#include <string>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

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

bool units_known(Units units) {
  return units == Units::microtesla || units == Units::gauss || units == Units::milligauss;
}

// Multiplier from the input unit to milligauss (1 gauss = 1000 mG = 100 uT); 1 when unknown.
double to_milligauss(Units units) {
  switch (units) {
    case Units::microtesla:
      return 10.0;
    case Units::gauss:
      return 1000.0;
    case Units::milligauss:
    case Units::counts:
    case Units::unknown:
      return 1.0;
  }
  return 1.0;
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

std::string header_comment(const StoredCalibration& cal, const json& result, const char* prefix) {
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
  return out;
}

std::string counts_warning(Units units, const char* prefix, const char* wanted_unit) {
  if (units_known(units)) return {};
  return std::string(prefix) + "WARNING: the input was in " +
         (units == Units::counts ? "raw counts" : "unknown units") +
         ", so the offsets below are in those units, NOT " + wanted_unit + ".\n" + prefix +
         "Multiply them by the driver's " + wanted_unit +
         " per count (its gain setting, e.g. HMC5883L at +-1.3 Ga: 1/1090 gauss per count)\n" +
         prefix + "before loading, or fit again with --units. The matrix is unitless.\n";
}

std::string render_c(const StoredCalibration& cal, const json& result) {
  std::string out = "/*\n";
  out += header_comment(cal, result, " * ");
  out +=
      " * Apply to a raw sample m (in " + unit_phrase(cal.units) + "):  c = K (m - b), that is\n";
  out += " *   c[i] = sum over j of mag_K[i][j] * (m[j] - mag_b[j])\n";
  out += " * |c| is about " + number_text(cal.target_field) +
         " where the field is as strong as at the calibration site\n * (fitted field radius " +
         number_text(cal.field_radius) + ", " + unit_phrase(cal.units) + ").\n";
  if (!units_known(cal.units)) {
    out += " * mag_b is in " + unit_phrase(cal.units) +
           ": recalibrate if the sensor's gain setting changes.\n";
  }
  out += " */\n";
  out += "const float mag_b[3] = {" + number_text(cal.b[0]) + "f, " + number_text(cal.b[1]) +
         "f, " + number_text(cal.b[2]) + "f};\n";
  out += "const float mag_K[3][3] = {\n";
  for (Eigen::Index r = 0; r < 3; ++r) {
    out += "    {" + number_text(cal.K(r, 0)) + "f, " + number_text(cal.K(r, 1)) + "f, " +
           number_text(cal.K(r, 2)) + "f},\n";
  }
  out += "};\n";
  return out;
}

AutopilotCalibration autopilot_from(const StoredCalibration& cal) {
  AutopilotCalibration out;
  out.offset = cal.b;
  out.matrix = symmetric_soft_iron(cal.K) * (cal.field_radius / cal.target_field);
  return out;
}

std::string param_line_ardupilot(const char* name, double value) {
  return std::string(name) + "," + number_text(value) + "\n";
}

std::string render_ardupilot(const StoredCalibration& cal, const json& result) {
  const AutopilotCalibration ap = autopilot_from(cal);
  const double scale = to_milligauss(cal.units);
  const Eigen::Vector3d ofs = -ap.offset * scale;  // ArduPilot adds OFS to the raw field
  const Eigen::Matrix3d& m = ap.matrix;
  std::string out;
  out += header_comment(cal, result, "# ");
  out +=
      "# ArduPilot parameters (Mission Planner .param file, NAME,VALUE) for the first compass;\n";
  out += "# use COMPASS_OFS2_/DIA2_/ODI2_ for the second. Assumes COMPASS_SCALE 1 (or unset).\n";
  out += "# ArduPilot applies field = M (raw + OFS), raw in milligauss, with\n";
  out += "# M = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]]\n";
  out += "# (AP_Compass_Backend::correct_field). Here OFS = -b and M = K_sym * field_radius, the\n";
  out += "# symmetric soft-iron matrix scaled so the field keeps its magnitude.\n";
  out += counts_warning(cal.units, "# ", "milligauss");
  for (Eigen::Index i = 0; i < 3; ++i) {
    if (m(i, i) < 0.2 || m(i, i) > 5.0) {
      out += "# NOTE: a DIA value is outside 0.2..5, which ArduPilot's own calibrator rejects;\n";
      out += "# check the fit before flying.\n";
      break;
    }
  }
  out += param_line_ardupilot("COMPASS_OFS_X", ofs[0]);
  out += param_line_ardupilot("COMPASS_OFS_Y", ofs[1]);
  out += param_line_ardupilot("COMPASS_OFS_Z", ofs[2]);
  out += param_line_ardupilot("COMPASS_DIA_X", m(0, 0));
  out += param_line_ardupilot("COMPASS_DIA_Y", m(1, 1));
  out += param_line_ardupilot("COMPASS_DIA_Z", m(2, 2));
  out += param_line_ardupilot("COMPASS_ODI_X", m(0, 1));
  out += param_line_ardupilot("COMPASS_ODI_Y", m(0, 2));
  out += param_line_ardupilot("COMPASS_ODI_Z", m(1, 2));
  return out;
}

std::string param_line_px4(const char* name, double value) {
  return std::string("param set ") + name + " " + number_text(value) + "\n";
}

std::string render_px4(const StoredCalibration& cal, const json& result) {
  const AutopilotCalibration ap = autopilot_from(cal);
  const double scale = to_milligauss(cal.units) / 1000.0;  // to gauss
  const Eigen::Vector3d off = ap.offset * (units_known(cal.units) ? scale : 1.0);
  const Eigen::Matrix3d& s = ap.matrix;
  std::string out;
  out += header_comment(cal, result, "# ");
  out += "# PX4 parameters for the first magnetometer calibration slot: paste into the PX4 shell\n";
  out += "# (MAVLink console). CAL_MAG0_ID must hold the sensor's device id.\n";
  out += "# PX4 applies corrected = S (raw - OFF), raw in gauss, with\n";
  out += "# S = [[XSCALE, XODIAG, YODIAG], [XODIAG, YSCALE, ZODIAG], [YODIAG, ZODIAG, ZSCALE]]\n";
  out +=
      "# (sensor_calibration::Magnetometer::Correct). Here OFF = b and S = K_sym * field_radius,\n";
  out += "# the symmetric soft-iron matrix scaled so the field keeps its magnitude.\n";
  out += counts_warning(cal.units, "# ", "gauss");
  out += param_line_px4("CAL_MAG0_XOFF", off[0]);
  out += param_line_px4("CAL_MAG0_YOFF", off[1]);
  out += param_line_px4("CAL_MAG0_ZOFF", off[2]);
  out += param_line_px4("CAL_MAG0_XSCALE", s(0, 0));
  out += param_line_px4("CAL_MAG0_YSCALE", s(1, 1));
  out += param_line_px4("CAL_MAG0_ZSCALE", s(2, 2));
  out += param_line_px4("CAL_MAG0_XODIAG", s(0, 1));
  out += param_line_px4("CAL_MAG0_YODIAG", s(0, 2));
  out += param_line_px4("CAL_MAG0_ZODIAG", s(1, 2));
  return out;
}

}  // namespace

Eigen::Matrix3d symmetric_soft_iron(const Eigen::Matrix3d& K) {
  // K^T K = A describes the ellipsoid (m - b)^T A (m - b) = 1 whatever the form of K; its
  // principal square root is the one factor of A that adds no rotation.
  const Eigen::Matrix3d a = K.transpose() * K;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(a);
  const Eigen::Vector3d root = eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return eigen.eigenvectors() * root.asDiagonal() * eigen.eigenvectors().transpose();
}

AutopilotCalibration autopilot_calibration(const nlohmann::json& result_json) {
  return autopilot_from(read_calibration(result_json));
}

const char* to_string(ExportFormat format) {
  switch (format) {
    case ExportFormat::json:
      return "json";
    case ExportFormat::c:
      return "c";
    case ExportFormat::ardupilot:
      return "ardupilot";
    case ExportFormat::px4:
      return "px4";
  }
  return "json";
}

std::optional<ExportFormat> parse_export_format(const std::string& text) {
  if (text == "json") return ExportFormat::json;
  if (text == "c") return ExportFormat::c;
  if (text == "ardupilot") return ExportFormat::ardupilot;
  if (text == "px4") return ExportFormat::px4;
  return std::nullopt;
}

std::string render_export(const nlohmann::json& result_json, ExportFormat format) {
  const StoredCalibration cal = read_calibration(result_json);
  switch (format) {
    case ExportFormat::json:
      return result_json.dump(2) + "\n";
    case ExportFormat::c:
      return render_c(cal, result_json);
    case ExportFormat::ardupilot:
      return render_ardupilot(cal, result_json);
    case ExportFormat::px4:
      return render_px4(cal, result_json);
  }
  return result_json.dump(2) + "\n";
}

}  // namespace magcal::report
