// Exports: golden checks for a known K and b, and the autopilots' own correction formulas
// (ArduPilot: field = M (raw + OFS) in mG; PX4: S (raw - OFF) in gauss) applied to the exported
// numbers must reproduce K (m - b) scaled to the field radius.
#include <cmath>
#include <fstream>
#include <map>
#include <numbers>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/LU>

#include "magcal/report/acceptance.hpp"
#include "magcal/report/report.hpp"
#include "text_files.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

// Exports print 9 significant digits (float precision); this is what reading them back loses.
constexpr double kPrintedRelativeTolerance = 2e-8;

Eigen::Matrix3d symmetric_test_K() {
  Eigen::Matrix3d K;
  K << 4.1e-3, 1.2e-4, -3.0e-4,  //
      1.2e-4, 3.9e-3, 2.0e-4,    //
      -3.0e-4, 2.0e-4, 4.7e-3;
  return K;
}

Eigen::Matrix3d upper_test_K() {  // the thesis's K_m
  Eigen::Matrix3d K;
  K << 4.08e-3, 2.54e-5, 5.36e-4, 0, 4.04e-3, -1.13e-4, 0, 0, 4.77e-3;
  return K;
}

json result_json_for(const Eigen::Matrix3d& K, const Eigen::Vector3d& b, double field_radius,
                     Units units, fit::Form form = fit::Form::symmetric,
                     double target_field = 1.0) {
  fit::FitResult result;
  result.model = fit::Model::full;
  result.form = form;
  result.K = K;
  result.b = b;
  result.field_radius = field_radius;
  result.target_field = target_field;
  result.verdict = fit::Verdict::good;
  ResultContext context;
  context.units = units;
  return result_to_json(result, context);
}

// Directions spread over the sphere (a Fibonacci lattice), for points on the fitted ellipsoid.
std::vector<Eigen::Vector3d> directions(int count) {
  std::vector<Eigen::Vector3d> out;
  const double golden_angle = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < count; ++i) {
    const double z = 1.0 - 2.0 * (i + 0.5) / count;
    const double r = std::sqrt(1.0 - z * z);
    out.emplace_back(r * std::cos(golden_angle * i), r * std::sin(golden_angle * i), z);
  }
  return out;
}

// Parameters of an export: "NAME,VALUE" (ArduPilot) or "param set NAME VALUE" (PX4) lines.
std::map<std::string, double> parse_params(const std::string& text) {
  std::map<std::string, double> params;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (line.rfind("param set ", 0) == 0) {
      std::istringstream fields(line.substr(10));
      std::string name;
      double value = 0;
      fields >> name >> value;
      EXPECT_FALSE(fields.fail()) << line;
      params[name] = value;
    } else {
      const auto comma = line.find(',');
      EXPECT_NE(comma, std::string::npos) << line;
      params[line.substr(0, comma)] = std::stod(line.substr(comma + 1));
    }
  }
  return params;
}

Eigen::Matrix3d symmetric_from(double dx, double dy, double dz, double ox, double oy, double oz) {
  Eigen::Matrix3d m;
  m << dx, ox, oy, ox, dy, oz, oy, oz, dz;
  return m;
}

// ArduPilot's correct_field(): field = M (raw + OFS).
Eigen::Matrix3d ardupilot_matrix(std::map<std::string, double>& p) {
  return symmetric_from(p.at("COMPASS_DIA_X"), p.at("COMPASS_DIA_Y"), p.at("COMPASS_DIA_Z"),
                        p.at("COMPASS_ODI_X"), p.at("COMPASS_ODI_Y"), p.at("COMPASS_ODI_Z"));
}

// PX4's Magnetometer::Correct(): S (raw - OFF).
Eigen::Matrix3d px4_matrix(std::map<std::string, double>& p) {
  return symmetric_from(p.at("CAL_MAG0_XSCALE"), p.at("CAL_MAG0_YSCALE"), p.at("CAL_MAG0_ZSCALE"),
                        p.at("CAL_MAG0_XODIAG"), p.at("CAL_MAG0_YODIAG"), p.at("CAL_MAG0_ZODIAG"));
}

// The default frames (internal HMC5883L): ArduPilot's AP_Compass_HMC5843 gives (-x, y, -z) of
// the datasheet axes, PX4's HMC5883 internal (y, -x, z). autopilot_pipeline_test.cpp covers
// every driver, external and orientation; these check the numbers of one frame exactly.
Eigen::Matrix3d ardupilot_axes() {
  return Eigen::Vector3d(-1, 1, -1).asDiagonal();
}
Eigen::Matrix3d px4_axes() {
  Eigen::Matrix3d d;
  d << 0, 1, 0, -1, 0, 0, 0, 0, 1;
  return d;
}

void expect_near_relative(const Eigen::Vector3d& actual, const Eigen::Vector3d& expected,
                          double scale, const std::string& what) {
  EXPECT_LE((actual - expected).norm(), kPrintedRelativeTolerance * 10 * scale)
      << what << ": " << actual.transpose() << " vs " << expected.transpose();
}

// The angles a rotation's name says ("ROTATION_ROLL_90_PITCH_315": roll 90, pitch 315), read
// from the name alone, so the table's numbers are checked against its names.
Eigen::Matrix3d rotation_by_name(const std::string& name) {
  double roll = 0, pitch = 0, yaw = 0;
  std::istringstream parts(name.substr(std::string("ROTATION_").size()));
  std::string axis, degrees;
  while (std::getline(parts, axis, '_') && axis != "NONE" && std::getline(parts, degrees, '_')) {
    (axis == "ROLL" ? roll : axis == "PITCH" ? pitch : yaw) = std::stod(degrees);
    EXPECT_TRUE(axis == "ROLL" || axis == "PITCH" || axis == "YAW") << name;
  }
  const double d = std::numbers::pi / 180;
  return (Eigen::AngleAxisd(yaw * d, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch * d, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll * d, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// Every value each autopilot's source defines, and no other, is the rotation its name says:
// ArduPilot's AP_Math/rotations.h 0..43, PX4's lib/conversion/rotation.h 0..47 (its
// get_rot_matrix is the Euler rotation of rot_lookup's whole degrees). ArduPilot's 38 is not
// its name's whole degrees: its Vector3::rotate case (AP_Math/vector3.cpp) is this matrix.
TEST(ExportOptions, EachAutopilotsRotationsAreWhatItsSourceDefines) {
  const std::map<int, std::string> ardupilot_from_38 = {{38, "ROTATION_ROLL_90_PITCH_68_YAW_293"},
                                                        {39, "ROTATION_PITCH_315"},
                                                        {40, "ROTATION_ROLL_90_PITCH_315"},
                                                        {41, "ROTATION_PITCH_7"},
                                                        {42, "ROTATION_ROLL_45"},
                                                        {43, "ROTATION_ROLL_315"}};
  const std::map<int, std::string> px4_from_38 = {
      {38, "ROTATION_ROLL_90_PITCH_68_YAW_293"}, {39, "ROTATION_PITCH_315"},
      {40, "ROTATION_ROLL_90_PITCH_315"},        {41, "ROTATION_ROLL_270_YAW_180"},
      {42, "ROTATION_ROLL_270_YAW_270"},         {43, "ROTATION_PITCH_90_YAW_180"},
      {44, "ROTATION_PITCH_9_YAW_180"},          {45, "ROTATION_PITCH_45"},
      {46, "ROTATION_ROLL_270_YAW_225"},         {47, "ROTATION_ROLL_270_YAW_315"}};
  Eigen::Matrix3d ardupilot_38;
  ardupilot_38 << 0.143038972, 0.368776487, -0.918446381, -0.332132778, -0.856289421, -0.395545503,
      -0.932323801, 0.361624570, 0;
  for (const auto& [format, last, named] :
       {std::tuple{ExportFormat::ardupilot, 43, &ardupilot_from_38},
        std::tuple{ExportFormat::px4, 47, &px4_from_38}}) {
    for (int value = 0; value <= last + 5; ++value) {
      const auto rotation = autopilot_rotation(format, value);
      ASSERT_EQ(rotation.has_value(), value <= last) << to_string(format) << " " << value;
      if (!rotation) continue;
      if (const auto it = named->find(value); it != named->end()) {
        EXPECT_EQ(rotation->name, it->second) << value;
      }
      const bool special = format == ExportFormat::ardupilot && value == 38;
      const Eigen::Matrix3d want = special ? ardupilot_38 : rotation_by_name(rotation->name);
      EXPECT_LE((rotation->matrix - want).cwiseAbs().maxCoeff(), special ? 1e-6 : 1e-12)
          << to_string(format) << " " << value << " " << rotation->name << "\n"
          << rotation->matrix;
    }
    EXPECT_FALSE(autopilot_rotation(ExportFormat::c, 0));
  }
  // Two values each names the same way and turns the same way: the enums agree up to 40.
  EXPECT_TRUE(autopilot_rotation(ExportFormat::px4, 37)
                  ->matrix.isApprox(autopilot_rotation(ExportFormat::ardupilot, 37)->matrix));
  ExportOptions options;
  options.orient = 44;
  EXPECT_NE(export_options_problem(ExportFormat::ardupilot, options), "");
  EXPECT_EQ(export_options_problem(ExportFormat::px4, options), "");
}

TEST(ExportOptions, QueryParametersAndCliOptionsAreParsedOneWay) {
  ExportOptions options;
  EXPECT_TRUE(set_export_option(options, "driver", "qmc5883l"));
  EXPECT_TRUE(set_export_option(options, "external", "1"));
  EXPECT_TRUE(set_export_option(options, "orient", " 38\t"));  // blanks dropped, as --columns'
  EXPECT_EQ(options.orient, 38);
  EXPECT_TRUE(set_export_option(options, "orient", "37"));
  EXPECT_EQ(options.driver, Driver::qmc5883l);
  EXPECT_TRUE(options.external);
  EXPECT_EQ(options.orient, 37);
  EXPECT_TRUE(set_export_option(options, "external", "false"));
  EXPECT_FALSE(options.external);
  EXPECT_FALSE(set_export_option(options, "format", "c"));  // not an export option: left alone
  // Out of range, signed, padded or too long: refused with the value named, options unchanged.
  for (const char* orient : {"48", "-1", "+2", "2 2", "0002", "", "99999999999"}) {
    try {
      set_export_option(options, "orient", orient);
      ADD_FAILURE() << "orient '" << orient << "' accepted";
    } catch (const std::invalid_argument& error) {
      EXPECT_NE(std::string(error.what()).find(std::string("'") + orient + "'"), std::string::npos)
          << error.what();
    }
  }
  EXPECT_EQ(options.orient, 37);
  EXPECT_THROW(set_export_option(options, "driver", "ak8963"), std::invalid_argument);
  EXPECT_THROW(set_export_option(options, "external", "yes"), std::invalid_argument);
  // The driver's names are its table's, no other: the refusal lists them, and the chip names
  // without the trailing l are not drivers.
  EXPECT_EQ(driver_names(),
            std::string(to_string(Driver::hmc5883l)) + ", " + to_string(Driver::qmc5883l));
  for (const char* unknown : {"foo", "hmc5883", "qmc5883"}) {
    try {
      set_export_option(options, "driver", unknown);
      ADD_FAILURE() << "driver '" << unknown << "' accepted";
    } catch (const std::invalid_argument& error) {
      EXPECT_EQ(std::string(error.what()),
                "driver '" + std::string(unknown) + "' is not one of " + driver_names());
    }
  }
  EXPECT_EQ(options.driver, Driver::qmc5883l);
}

// A bad "external" names every value it takes, and each value it names is taken.
TEST(ExportOptions, ABadExternalListsEveryValueTaken) {
  ExportOptions options;
  const std::string prefix = "external 'yes' is not one of ";
  std::string listed;
  try {
    set_export_option(options, "external", "yes");
    ADD_FAILURE() << "external 'yes' accepted";
  } catch (const std::invalid_argument& error) {
    listed = error.what();
  }
  ASSERT_EQ(listed.rfind(prefix, 0), 0u) << listed;
  EXPECT_EQ(listed.substr(prefix.size()), "true, false, 1, 0");
  std::istringstream values(listed.substr(prefix.size()));
  for (std::string value; std::getline(values >> std::ws, value, ',');)
    EXPECT_TRUE(set_export_option(options, "external", value)) << value;
}

// The codes the docs list for an export refused (web/API.md's GET /result row, README.md's
// "Rig integration") are exactly the table's: a new refusal is documented or this fails.
std::set<std::string> codes_in(const std::string& text, const std::string& after) {
  std::set<std::string> codes;
  const std::size_t start = text.find(after);
  if (start == std::string::npos) return codes;
  const std::size_t end = text.find(')', start + after.size());
  const std::string list = text.substr(start + after.size(), end - start - after.size());
  const std::regex code("`([A-Z0-9_]+)`");
  for (auto it = std::sregex_iterator(list.begin(), list.end(), code); it != std::sregex_iterator();
       ++it)
    codes.insert((*it)[1]);
  return codes;
}

// The file's text with each run of blanks and line ends as one space, as a reader sees prose.
std::string file_text(const char* path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return std::regex_replace(text.str(), std::regex("[ \n]+"), " ");
}

TEST(ExportRefusal, TheDocsListEveryCodeOfTheTable) {
  std::set<std::string> table;
  std::istringstream names(export_refusal_codes());
  for (std::string name; std::getline(names >> std::ws, name, ',');) table.insert(name);
  ASSERT_EQ(table.size(), 4u) << export_refusal_codes();
  EXPECT_TRUE(table.contains(to_string(ExportRefusal::px4_limits)));
  EXPECT_EQ(codes_in(file_text(MAGCAL_API_MD), "when the target would refuse the calibration ("),
            table);
  EXPECT_EQ(codes_in(file_text(MAGCAL_README_MD), "An export the target refuses ("), table);
}

TEST(ArdupilotExport, OffsetsAreMinusBInMilligaussAndTheMatrixIsKTimesTheRadius) {
  // Scaled so K (m - b) = 1 on a 48 uT sphere: DIA near 1, inside ArduPilot's 0.2..5.
  const Eigen::Matrix3d K = symmetric_test_K() * 5;
  const Eigen::Vector3d b(-6.316, -20.961, -3.862);  // uT
  const double radius_ut = 48.0;
  auto p = parse_params(
      render_export(result_json_for(K, b, radius_ut, Units::microtesla), ExportFormat::ardupilot));
  ASSERT_EQ(p.size(), 11u);  // OFS, DIA, ODI, SCALE, EXTERNAL
  EXPECT_EQ(p.at("COMPASS_SCALE"), 1);
  EXPECT_EQ(p.at("COMPASS_EXTERNAL"), 0);
  // -T b with T = (-x, y, -z), 1 uT = 10 mG.
  EXPECT_NEAR(p.at("COMPASS_OFS_X"), -63.16, 1e-6);
  EXPECT_NEAR(p.at("COMPASS_OFS_Y"), 209.61, 1e-6);
  EXPECT_NEAR(p.at("COMPASS_OFS_Z"), -38.62, 1e-6);
  const Eigen::Matrix3d T = ardupilot_axes();
  const Eigen::Matrix3d M = ardupilot_matrix(p);
  EXPECT_LE((M - T * K * T.transpose() * radius_ut).norm(),
            kPrintedRelativeTolerance * 10 * M.norm());

  // ArduPilot's formula on points of the ellipsoid, in its frame, is K (m - b) * R in mG.
  const Eigen::Vector3d ofs(p.at("COMPASS_OFS_X"), p.at("COMPASS_OFS_Y"), p.at("COMPASS_OFS_Z"));
  for (const Eigen::Vector3d& u : directions(50)) {
    const Eigen::Vector3d m_ut = b + K.inverse() * u;
    const Eigen::Vector3d field_mg = M * (T * m_ut * 10.0 + ofs);
    expect_near_relative(field_mg, T * K * (m_ut - b) * radius_ut * 10.0, 480, "field");
    EXPECT_NEAR(field_mg.norm(), radius_ut * 10.0, 1e-4);
  }
}

// An external compass: the driver's YAW_90, then ROTATION_ROLL_180, the rotation
// Compass::_probe_external_i2c_compasses probes either chip with, take (-x, y, -z) to
// (-y, x, z), so OFS = (b_y, -b_x, -b_z) in mG, worked out here by hand (the chain without
// the probe rotation gave (b_y, b_x, b_z)).
TEST(ArdupilotExport, AnExternalCompassIsCorrectedInTheFrameItsProbeRotationLeaves) {
  const Eigen::Matrix3d K = symmetric_test_K() * 5;
  const Eigen::Vector3d b(-6.316, -20.961, -3.862);  // uT
  for (const Driver driver : {Driver::hmc5883l, Driver::qmc5883l}) {
    SCOPED_TRACE(to_string(driver));
    ExportOptions options;
    options.driver = driver;
    options.external = true;
    const std::string text = render_export(result_json_for(K, b, 48.0, Units::microtesla),
                                           ExportFormat::ardupilot, options);
    EXPECT_NE(text.find("ROTATION_ROLL_180"), std::string::npos) << text;
    const auto p = parse_params(text);
    EXPECT_NEAR(p.at("COMPASS_OFS_X"), -209.61, 1e-6);
    EXPECT_NEAR(p.at("COMPASS_OFS_Y"), 63.16, 1e-6);
    EXPECT_NEAR(p.at("COMPASS_OFS_Z"), 38.62, 1e-6);
    EXPECT_EQ(p.at("COMPASS_EXTERNAL"), 1);
    EXPECT_EQ(p.at("COMPASS_ORIENT"), 0);
  }
}

TEST(ArdupilotExport, UpperFormBecomesTheSymmetricMatrixOfTheSameEllipsoid) {
  const Eigen::Matrix3d K = upper_test_K();
  const Eigen::Vector3d b(-63.16, -209.61, -38.62);
  const double radius_mg = 480.0;
  auto p = parse_params(
      render_export(result_json_for(K, b, radius_mg, Units::milligauss, fit::Form::upper),
                    ExportFormat::ardupilot));
  const Eigen::Matrix3d M = ardupilot_matrix(p);  // symmetric by construction of the format
  const Eigen::Matrix3d T = ardupilot_axes();
  // Same ellipsoid, in ArduPilot's frame: M^T M = R^2 T K^T K T^T.
  const Eigen::Matrix3d expected_a = T * K.transpose() * K * T.transpose() * radius_mg * radius_mg;
  EXPECT_LE((M.transpose() * M - expected_a).norm(), 1e-6 * expected_a.norm());
  // No rotation: M is positive definite (its own principal root).
  EXPECT_EQ(M.llt().info(), Eigen::Success);
  EXPECT_NEAR(p.at("COMPASS_OFS_X"), -63.16, 1e-6);  // mG in, mG out; -(-x) of -b
  const Eigen::Vector3d ofs(p.at("COMPASS_OFS_X"), p.at("COMPASS_OFS_Y"), p.at("COMPASS_OFS_Z"));
  for (const Eigen::Vector3d& u : directions(50)) {
    const Eigen::Vector3d m = b + K.inverse() * u;
    EXPECT_NEAR((M * (T * m + ofs)).norm(), radius_mg, 1e-4 * radius_mg);
  }
}

// ArduPilot's defaults-file loader as its source reads a file (AP_Param::count_defaults_in_file):
// fgets(line, 99) into char line[100], so a longer line comes in pieces, and a piece not starting
// with '#' is parsed as NAME VALUE (split at ", =\t").
std::vector<std::string> ardupilot_loader_pieces(const std::string& text) {
  std::vector<std::string> pieces;
  std::size_t at = 0;
  while (at < text.size()) {
    const std::size_t newline = text.find('\n', at);
    const std::size_t line_end = newline == std::string::npos ? text.size() : newline + 1;
    const std::size_t end = std::min(line_end, at + 98);
    pieces.push_back(text.substr(at, end - at));
    at = end;
  }
  return pieces;
}

TEST(ArdupilotExport, EveryLineReachesTheDefaultsLoaderWhole) {
  // The longest comment lines: the upper form's note, the frame lines, and a label of 200 bytes
  // with blanks and one without, a by-id bridge path and a USB product name.
  for (const std::string& label : {std::string(200, 'L'), [] {
                                     std::string words;
                                     while (words.size() < 195)
                                       words += "rig bench COMPASS_OFS_X 3 ";
                                     return words;
                                   }()}) {
    for (const bool external : {false, true}) {
      json result = result_json_for(upper_test_K(), Eigen::Vector3d(-63.16, -209.61, -38.62), 480.0,
                                    Units::milligauss, fit::Form::upper);
      result["session_id"] = "20261224-083506-1";
      result["label"] = label;
      result["bridge"] = {{"path", "/dev/magcal-bridge"},
                          {"kind", "tty"},
                          {"by_id",
                           "/dev/serial/by-id/usb-Arduino__www.arduino.cc__0043_"
                           "75833353035351F0E1A1-if00"},
                          {"usb",
                           {{"vendor_id", "2341"},
                            {"product_id", "0043"},
                            {"serial", "75833353035351F0E1A1"},
                            {"product", "Arduino Uno"}}}};
      ExportOptions options;
      options.external = external;
      const std::string text = render_export(result, ExportFormat::ardupilot, options);
      std::size_t params = 0;
      for (const std::string& piece : ardupilot_loader_pieces(text)) {
        ASSERT_EQ(piece.back(), '\n') << "a line longer than the loader's buffer: " << piece;
        if (piece.front() == '#') continue;
        ++params;
        EXPECT_EQ(piece.rfind("COMPASS_", 0), 0u) << "not a parameter line: " << piece;
      }
      EXPECT_EQ(params, external ? 12u : 11u) << text;
      // The label is all there, over its continued lines (blanks aside: it breaks at them).
      std::string joined;
      for (const std::string& piece : ardupilot_loader_pieces(text)) {
        joined += piece.rfind("#   ", 0) == 0 ? piece.substr(4) : "\n" + piece;
      }
      const auto without_blanks = [](std::string s) {
        std::erase_if(s, [](char c) { return c == ' ' || c == '\n'; });
        return s;
      };
      EXPECT_NE(without_blanks(joined).find("#label:" + without_blanks(label) + "#"),
                std::string::npos)
          << joined;
    }
  }
}

TEST(Export, ALabelOfMultiByteCharactersSurvivesWholeInEveryExport) {
  // The longest labels /start takes (200 bytes) of 2-, 3- and 4-byte characters, and one that
  // mixes them so a line's end falls on each kind: the ArduPilot export wraps its comment lines
  // at 97 bytes, which must fall between characters.
  for (const std::string& label : {[] {
                                     std::string s;
                                     for (int i = 0; i < 100; ++i) s += "\u00e9";  // é
                                     return s;
                                   }(),
                                   [] {
                                     std::string s;
                                     for (int i = 0; i < 66; ++i) s += "\u20ac";  // €
                                     return s;
                                   }(),
                                   [] {
                                     std::string s;
                                     for (int i = 0; i < 50; ++i) s += "\U0001D11E";  // 𝄞
                                     return s;
                                   }(),
                                   [] {
                                     std::string s = "x";
                                     while (s.size() < 190) s += "\u00e9\u20ac\U0001D11E";
                                     return s;
                                   }()}) {
    json result = result_json_for(symmetric_test_K(), Eigen::Vector3d(-63.16, -209.61, -38.62),
                                  480.0, Units::milligauss);
    result["session_id"] = "20261224-083506-1";
    result["label"] = label;
    for (const ExportFormat format :
         {ExportFormat::json, ExportFormat::c, ExportFormat::ardupilot, ExportFormat::px4}) {
      const std::string text = render_export(result, format, {});
      ASSERT_TRUE(testing::is_utf8(text)) << to_string(format) << ":\n" << text;
      if (format == ExportFormat::json) {
        EXPECT_EQ(json::parse(text)["label"], label);
        continue;
      }
      // The comment lines joined again where the ArduPilot export continued one (it may break
      // at the blank after "label:"; these labels have none of their own).
      std::string joined;
      std::istringstream lines(text);
      for (std::string line; std::getline(lines, line);) {
        if (format == ExportFormat::ardupilot && line.rfind("#   ", 0) == 0)
          joined += line.substr(4);
        else
          joined += "\n" + line;
      }
      std::erase(joined, ' ');
      EXPECT_NE(joined.find("label:" + label + "\n"), std::string::npos)
          << to_string(format) << ":\n"
          << text;
    }
  }
}

TEST(ArdupilotExport, RawCountsAreRefusedNotExportedWithAWarning) {
  const Eigen::Vector3d b(-63.16, -209.61, -38.62);
  const json result = result_json_for(upper_test_K(), b, 230.0, Units::counts, fit::Form::upper);
  for (const ExportFormat format : {ExportFormat::ardupilot, ExportFormat::px4}) {
    try {
      render_export(result, format);
      ADD_FAILURE() << "exported counts as " << to_string(format);
    } catch (const ExportRefused& refused) {
      EXPECT_EQ(refused.code(), "UNITS_NOT_PHYSICAL");
      EXPECT_NE(std::string(refused.what()).find("counts"), std::string::npos) << refused.what();
    }
  }
}

// The advice names what the user who asked can change: `magcal fit --units` for the command,
// magcald's --units and a new session for the daemon (a stored counts session cannot be refit
// in uT); the rest of the message is the same.
TEST(AutopilotExports, TheUnitsRefusalsAdviceFitsWhoAskedForTheExport) {
  const json result = result_json_for(upper_test_K(), Eigen::Vector3d(-63.16, -209.61, -38.62),
                                      230.0, Units::counts, fit::Form::upper);
  const auto said = [&](ExportCaller caller) {
    ExportOptions options;
    options.caller = caller;
    try {
      render_export(result, ExportFormat::ardupilot, options);
    } catch (const ExportRefused& refused) {
      EXPECT_EQ(refused.code(), "UNITS_NOT_PHYSICAL");
      return std::string(refused.what());
    }
    return std::string("exported");
  };
  const std::string command = said(ExportCaller::fit_command);
  const std::string daemon = said(ExportCaller::daemon);
  const std::string common = "the result is in counts; ArduPilot needs a field in mG: ";
  EXPECT_EQ(command.rfind(common, 0), 0u) << command;
  EXPECT_EQ(daemon.rfind(common, 0), 0u) << daemon;
  EXPECT_NE(command.find("`magcal fit --units`"), std::string::npos) << command;
  EXPECT_EQ(daemon.find("magcal fit"), std::string::npos) << daemon;
  EXPECT_NE(daemon.find("new session under magcald's `--units uT`"), std::string::npos) << daemon;
  EXPECT_NE(daemon.find("cannot be refit in uT"), std::string::npos) << daemon;
}

// The refusal table: every code parses back to its refusal, and only the units refusal is one
// no new rotation can change (--until-pass stops on it at once).
TEST(ExportRefusals, EachCodeParsesBackAndOnlyTheUnitsRefusalIgnoresTheSamples) {
  for (const auto refusal : {ExportRefusal::ardupilot_limits, ExportRefusal::px4_limits,
                             ExportRefusal::units_not_physical, ExportRefusal::not_a_float}) {
    EXPECT_EQ(parse_export_refusal(to_string(refusal)), refusal) << to_string(refusal);
    EXPECT_EQ(depends_on_samples(refusal), refusal != ExportRefusal::units_not_physical)
        << to_string(refusal);
  }
  EXPECT_FALSE(parse_export_refusal("TOO_FEW_SAMPLES").has_value());
  EXPECT_EQ(export_refusal_names(false), "UNITS_NOT_PHYSICAL");
}

// Every refusal a run can meet, judged by the table that spells it: the setup's (an option, the
// prior, the units) no rotation changes, the samples' a new rotation may; a code none knows is
// taken as the samples' (turning again costs time, never a wrong pass).
TEST(Refusals, OnlyTheSetupsRefusalsIgnoreTheSamples) {
  for (const char* setup :
       {"INVALID_OPTION", "BAD_PRIOR", "PRIOR_UNITS", "PRIOR_GAIN", "UNITS_MISMATCH",
        "GAIN_MISMATCH", "BAD_CALIBRATION", "UNITS_NOT_PHYSICAL"})
    EXPECT_FALSE(refusal_depends_on_samples(setup)) << setup;
  for (const char* samples :
       {"TOO_FEW_SAMPLES", "NON_FINITE_INPUT", "DEGENERATE_GEOMETRY", "NOT_AN_ELLIPSOID",
        "NUMERICAL_FAILURE", "OUTLIERS_DOMINATE", "SAMPLES_OUT_OF_RANGE", "ARDUPILOT_LIMITS",
        "PX4_LIMITS", "NOT_A_FLOAT", "SOMETHING_NEW"})
    EXPECT_TRUE(refusal_depends_on_samples(samples)) << samples;
  EXPECT_EQ(setup_refusal_names(),
            "INVALID_OPTION, BAD_PRIOR, PRIOR_UNITS, PRIOR_GAIN, UNITS_MISMATCH, GAIN_MISMATCH, "
            "BAD_CALIBRATION, UNITS_NOT_PHYSICAL");
  EXPECT_EQ(to_string(InputRefusal::prior_units), std::string("PRIOR_UNITS"));
  EXPECT_EQ(magcal::fit::parse_refusal_code("INVALID_OPTION"),
            magcal::fit::RefusalCode::invalid_option);
  EXPECT_FALSE(magcal::fit::parse_refusal_code("BAD_PRIOR").has_value());
}

// PX4's checks: an offset beyond 1.3 G (its calibration warns of saturation) or a field
// outside the 0.05..0.85 G its EKF2 takes for Earth's is refused. Samples in uT fitted as if
// they were gauss (field 48 "G") or mG (0.048 G) are the unit mistakes this catches.
TEST(Px4Export, BreakingPx4sLimitsIsRefusedWithTheReason) {
  const Eigen::Matrix3d K = symmetric_test_K();
  auto refusal = [&](const Eigen::Vector3d& bias, double radius, Units units) {
    try {
      render_export(result_json_for(K, bias, radius, units), ExportFormat::px4);
    } catch (const ExportRefused& refused) {
      EXPECT_EQ(refused.code(), "PX4_LIMITS");
      return std::string(refused.what());
    }
    return std::string("exported");
  };
  const Eigen::Vector3d b_ut(-6.316, -20.961, -3.862);
  EXPECT_EQ(refusal(b_ut, 48.0, Units::microtesla), "exported");
  // 1.5 G of hard iron in Earth's field: the offset itself.
  EXPECT_NE(refusal(Eigen::Vector3d(0, 1.5, 0), 0.48, Units::gauss).find("beyond the 1.3 G"),
            std::string::npos);
  // uT taken as gauss breaks the offset too, but the field is what says why.
  EXPECT_NE(refusal(b_ut, 48.0, Units::gauss).find("field radius 48.0 G"), std::string::npos);
  EXPECT_NE(refusal(b_ut * 0.01, 48.0, Units::gauss).find("field radius 48"), std::string::npos);
  EXPECT_NE(refusal(b_ut, 48.0, Units::milligauss).find("field radius 0.048"), std::string::npos);
}

TEST(ArdupilotExport, BreakingArduPilotsLimitsIsRefusedWithTheReason) {
  const Eigen::Vector3d b(-6.316, -20.961, -3.862);  // uT
  auto refusal = [&](const Eigen::Matrix3d& K, const Eigen::Vector3d& bias, double radius_ut) {
    try {
      render_export(result_json_for(K, bias, radius_ut, Units::microtesla),
                    ExportFormat::ardupilot);
    } catch (const ExportRefused& refused) {
      EXPECT_EQ(refused.code(), "ARDUPILOT_LIMITS");
      return std::string(refused.what());
    }
    return std::string("exported");
  };
  // DIA 10: outside 0.2..5.
  EXPECT_NE(refusal(Eigen::Vector3d(10, 1, 1).asDiagonal() * (1.0 / 48), b, 48).find("DIA_X"),
            std::string::npos);
  // ODI 1.2: not within |ODI| < 1.
  Eigen::Matrix3d odd = Eigen::Matrix3d::Identity() * 2;
  odd(0, 1) = odd(1, 0) = 1.2;
  EXPECT_NE(refusal(odd / 48, b, 48).find("ODI_X"), std::string::npos);
  // 200 uT = 2000 mG of hard iron: beyond COMPASS_OFFS_MAX's 1800.
  EXPECT_NE(refusal(symmetric_test_K() * 5, Eigen::Vector3d(0, 200, 0), 48).find("OFS_Y"),
            std::string::npos);
  // A 10 uT field is 100 mG: below ArduPilot's 150.
  EXPECT_NE(refusal(symmetric_test_K() * 24, b, 10).find("field radius"), std::string::npos);
}

// fit_acceptable holds each COMPASS_OFS_ axis below 1800 mG, the pre-arm check
// (AP_Arming::compass_checks) the vector's length: 105 uT on each axis is 1050 mG, whose
// length 1818.65 mG ArduPilot will not arm with; 103 uT (1784 mG) it will.
TEST(ArdupilotExport, AnOffsetWhoseLengthIsBeyondTheLimitIsRefusedAsThePreArmCheckDoes) {
  const Eigen::Matrix3d K = symmetric_test_K() * 5;
  const auto refusal = [&](const Eigen::Vector3d& bias, const ExportOptions& options) {
    try {
      render_export(result_json_for(K, bias, 48.0, Units::microtesla), ExportFormat::ardupilot,
                    options);
    } catch (const ExportRefused& refused) {
      EXPECT_EQ(refused.code(), "ARDUPILOT_LIMITS");
      return std::string(refused.what());
    }
    return std::string("exported");
  };
  ExportOptions external;
  external.external = true;
  external.orient = 38;  // the length is the same in every frame the file may be written in
  for (const ExportOptions& options : {ExportOptions{}, external}) {
    const std::string said = refusal(Eigen::Vector3d(105, 105, 105), options);
    EXPECT_NE(said.find("|OFS| = 1818.65"), std::string::npos) << said;
    EXPECT_NE(said.find("pre-arm"), std::string::npos) << said;
    EXPECT_NE(said.find("\"Compass offsets too high\""), std::string::npos) << said;
    EXPECT_EQ(refusal(Eigen::Vector3d(103, 103, 103), options), "exported");
    EXPECT_EQ(refusal(Eigen::Vector3d(0, 179, 0), options), "exported");
  }
  // One axis beyond: fit_acceptable's own check, naming the axis. Written in orientation 38 the
  // same hard iron is spread over three axes each below 1800 mG: the length still refuses it.
  const std::string axis = refusal(Eigen::Vector3d(0, 0, 181), ExportOptions{});
  EXPECT_NE(axis.find("COMPASS_OFS_Z = 1810.0 mG"), std::string::npos) << axis;
  const std::string spread = refusal(Eigen::Vector3d(0, 0, 181), external);
  EXPECT_NE(spread.find("|OFS| = 1810.0 mG"), std::string::npos) << spread;
}

// A wrong unit breaks the offsets too (counts taken as uT: a field of 5230 mG, offsets of
// 4700 mG): the field is checked first, and both autopilots ask the same question.
TEST(AutopilotExports, AFieldFarFromEarthsIsSaidBeforeTheOffsetsItScales) {
  const Eigen::Vector3d b_counts(-63.16, -469.86, -38.62);  // HMC5883L counts, taken as uT
  const json result = result_json_for(symmetric_test_K() / 10, b_counts, 523.0, Units::microtesla);
  for (const auto& [format, says] : {std::pair{ExportFormat::ardupilot, "field radius 5230.0 mG"},
                                     std::pair{ExportFormat::px4, "field radius 5.23 G"}}) {
    try {
      render_export(result, format);
      ADD_FAILURE() << "exported as " << to_string(format);
    } catch (const ExportRefused& refused) {
      const std::string what = refused.what();
      EXPECT_NE(what.find(says), std::string::npos) << what;
      EXPECT_NE(what.find(": are the samples' units right?"), std::string::npos) << what;
      EXPECT_EQ(what.find("OFS"), std::string::npos) << what;
      EXPECT_EQ(what.find("OFF"), std::string::npos) << what;
    }
  }
}

TEST(ArdupilotExport, FieldScaledKIsNormalisedByTheTargetField) {
  // K fitted to |C| = 50 (--field 50): the matrix still keeps the measured radius.
  const Eigen::Matrix3d K = symmetric_test_K() * 5 * 50.0;
  const Eigen::Vector3d b(1, 2, 3);
  auto p = parse_params(
      render_export(result_json_for(K, b, 48.0, Units::microtesla, fit::Form::symmetric, 50.0),
                    ExportFormat::ardupilot));
  EXPECT_NEAR(p.at("COMPASS_DIA_X"), symmetric_test_K()(0, 0) * 5 * 48.0, 1e-7);
}

TEST(Px4Export, OffsetsArePlusBInGaussAndScaleTimesRawMinusOffsetIsTheField) {
  const Eigen::Matrix3d K = symmetric_test_K();
  const Eigen::Vector3d b(-6.316, -20.961, -3.862);  // uT
  const double radius_ut = 48.0;
  const std::string text =
      render_export(result_json_for(K, b, radius_ut, Units::microtesla), ExportFormat::px4);
  auto p = parse_params(text);
  ASSERT_EQ(p.size(), 9u);  // internal: no CAL_MAG0_ROT (PX4 forces -1)
  // +D b with D = (y, -x, z), 1 uT = 0.01 gauss.
  EXPECT_NEAR(p.at("CAL_MAG0_XOFF"), -0.20961, 1e-9);
  EXPECT_NEAR(p.at("CAL_MAG0_YOFF"), 0.06316, 1e-9);
  EXPECT_NEAR(p.at("CAL_MAG0_ZOFF"), -0.03862, 1e-9);
  const Eigen::Matrix3d D = px4_axes();
  const Eigen::Matrix3d S = px4_matrix(p);
  EXPECT_LE((S - D * K * D.transpose() * radius_ut).norm(),
            kPrintedRelativeTolerance * 10 * S.norm());
  const Eigen::Vector3d off(p.at("CAL_MAG0_XOFF"), p.at("CAL_MAG0_YOFF"), p.at("CAL_MAG0_ZOFF"));
  for (const Eigen::Vector3d& u : directions(50)) {
    const Eigen::Vector3d m_ut = b + K.inverse() * u;
    const Eigen::Vector3d field_gauss = S * (D * m_ut * 0.01 - off);
    expect_near_relative(field_gauss, D * K * (m_ut - b) * radius_ut * 0.01, 0.48, "field");
  }
}

TEST(Px4Export, GaussInputIsNotRescaled) {
  const Eigen::Vector3d b(0.148, 0.390, -0.059);
  auto p = parse_params(render_export(
      result_json_for(symmetric_test_K() * 1000, b, 0.31, Units::gauss), ExportFormat::px4));
  EXPECT_NEAR(p.at("CAL_MAG0_XOFF"), 0.390, 1e-9);   // D b: y first
  EXPECT_NEAR(p.at("CAL_MAG0_YOFF"), -0.148, 1e-9);  // then -x
}

// An internal compass's orient is the board's SENS_BOARD_ROT, which PX4 applies after the
// correction: the values do not change with it, and the header says so, as the ArduPilot file
// names its AHRS_ORIENTATION.
TEST(Px4Export, AnInternalCompassSaysItsOrientIsTheBoardsAndChangesNoValue) {
  // Scaled so K (m - b) = 1 on a 48 uT sphere: inside both autopilots' limits.
  const json result = result_json_for(symmetric_test_K() * 5, Eigen::Vector3d(-6.3, -20.9, -3.8),
                                      48.0, Units::microtesla);
  ExportOptions rotated;
  rotated.orient = 2;
  const std::string text = render_export(result, ExportFormat::px4, rotated);
  EXPECT_NE(text.find("# R: orientation 2 (the board's SENS_BOARD_ROT, not set here), which "
                      "changes none\n# of these values: PX4 applies it after S and OFF.\n"),
            std::string::npos)
      << text;
  EXPECT_EQ(parse_params(text), parse_params(render_export(result, ExportFormat::px4)));
  EXPECT_EQ(text.find("CAL_MAG0_ROT 2"), std::string::npos) << text;
  const std::string ardupilot = render_export(result, ExportFormat::ardupilot, rotated);
  EXPECT_NE(ardupilot.find("orientation 2 (the board's AHRS_ORIENTATION, not set here)"),
            std::string::npos)
      << ardupilot;
  // External: CAL_MAG0_ROT is set, and the board's orientation is not in the file.
  ExportOptions external = rotated;
  external.external = true;
  const std::string set = render_export(result, ExportFormat::px4, external);
  EXPECT_NE(set.find("\nparam set CAL_MAG0_ROT 2\n"), std::string::npos) << set;
  EXPECT_EQ(set.find("not set here"), std::string::npos) << set;
}

TEST(CExport, NeverPrintsANumberThatIsNotACFloat) {
  // A target field of 1e-100 makes K ~ 1e97: no float holds it, so no file is written.
  json result = result_json_for(symmetric_test_K() * 1e100, Eigen::Vector3d(1, 2, 3), 48.0,
                                Units::microtesla, fit::Form::symmetric, 1e-100);
  try {
    render_export(result, ExportFormat::c);
    ADD_FAILURE() << "printed a literal beyond FLT_MAX";
  } catch (const ExportRefused& refused) {
    EXPECT_EQ(refused.code(), "NOT_A_FLOAT");
    EXPECT_NE(std::string(refused.what()).find("K[0][0]"), std::string::npos) << refused.what();
  }
}

TEST(CExport, HoldsKAndBAsFloatInitialisersAndSaysHowToApplyThem) {
  const Eigen::Matrix3d K = upper_test_K();
  const Eigen::Vector3d b(-63.16, -209.61, -38.62);
  const std::string text =
      render_export(result_json_for(K, b, 230.0, Units::counts, fit::Form::upper), ExportFormat::c);
  EXPECT_NE(text.find("c = K (m - b)"), std::string::npos) << text;
  EXPECT_NE(text.find("const float mag_b[3] = {-63.16f, -209.61f, -38.62f};"), std::string::npos)
      << text;
  EXPECT_NE(text.find("const float mag_K[3][3] = {\n    {0.00408f, 2.54e-05f, 0.000536f},\n"
                      "    {0.0f, 0.00404f, -0.000113f},\n    {0.0f, 0.0f, 0.00477f},\n};"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("Units: mag_b and m in raw counts; mag_K per that unit (|c| ~ 1.0)"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("Form upper"), std::string::npos) << text;
}

// A good verdict can fail the station's limits: each export's header says so beside the verdict,
// naming the failing check and its limit, so the file alone does not read as a pass.
TEST(Export, HeadersSayTheAcceptanceBesideTheVerdict) {
  // Scaled so K (m - b) = 1 on a 48 uT sphere, inside ArduPilot's and PX4's limits.
  json result = result_json_for(symmetric_test_K() * 5, Eigen::Vector3d(-6.3, -21.0, -3.9), 48.0,
                                Units::microtesla);
  for (const ExportFormat format : {ExportFormat::c, ExportFormat::ardupilot, ExportFormat::px4}) {
    EXPECT_EQ(render_export(result, format).find("acceptance"), std::string::npos)
        << "no limits, no acceptance line";
  }
  result["acceptance"] =
      evaluate_acceptance(result, parse_acceptance_list("coverage_min=0.99,verdicts=good"));
  ASSERT_FALSE(result["acceptance"]["pass"].get<bool>()) << result["acceptance"];
  const std::regex failed(
      "\\n(# | \\* )verdict: good\\n(# | \\* )acceptance: FAIL: "
      "coverage_min [0-9.e+-]+ \\(limit 0\\.99\\)\\n");
  for (const ExportFormat format : {ExportFormat::c, ExportFormat::ardupilot, ExportFormat::px4}) {
    const std::string text = render_export(result, format);
    EXPECT_TRUE(std::regex_search(text, failed)) << text;
    EXPECT_EQ(text.find("verdicts"), std::string::npos) << "a passing check is not listed\n"
                                                        << text;
  }
  result["acceptance"] = evaluate_acceptance(result, parse_acceptance_list("verdicts=good"));
  const std::string text = render_export(result, ExportFormat::ardupilot);
  EXPECT_NE(text.find("\n# verdict: good\n# acceptance: pass (1 check)\n"), std::string::npos)
      << text;
}

TEST(JsonExport, IsTheResultPrettyPrinted) {
  const json result =
      result_json_for(symmetric_test_K(), Eigen::Vector3d(1, 2, 3), 48.0, Units::microtesla);
  const std::string text = render_export(result, ExportFormat::json);
  EXPECT_EQ(json::parse(text), result);
  EXPECT_NE(text.find("\n  \"calibration\""), std::string::npos);
}

TEST(Export, RejectsJsonWithoutACalibration) {
  EXPECT_THROW(
      render_export(json::parse(R"({"error":{"code":"X","message":"y"}})"), ExportFormat::c),
      std::invalid_argument);
  json result = result_json_for(symmetric_test_K(), Eigen::Vector3d(1, 2, 3), 48.0, Units::gauss);
  result["calibration"]["K"][1] = json::array({1, 2});
  EXPECT_THROW(render_export(result, ExportFormat::ardupilot), std::invalid_argument);
  result = result_json_for(symmetric_test_K(), Eigen::Vector3d(1, 2, 3), 48.0, Units::gauss);
  result["calibration"]["field_radius"] = -1;
  EXPECT_THROW(render_export(result, ExportFormat::px4), std::invalid_argument);
  result["calibration"]["field_radius"] = "big";
  EXPECT_THROW(render_export(result, ExportFormat::px4), std::invalid_argument);
}

TEST(Export, FormatNamesParse) {
  for (ExportFormat f :
       {ExportFormat::json, ExportFormat::c, ExportFormat::ardupilot, ExportFormat::px4}) {
    EXPECT_EQ(parse_export_format(to_string(f)), f);
  }
  EXPECT_FALSE(parse_export_format("mavlink").has_value());
}

TEST(SymmetricSoftIron, IsThePrincipalRootOfKtK) {
  const Eigen::Matrix3d K = upper_test_K();
  const Eigen::Matrix3d S = symmetric_soft_iron(K);
  // Round-off of a 3x3 eigen-decomposition of entries ~1e-3: far below 1e-12 of K's size.
  constexpr double kRoundOff = 1e-12;
  EXPECT_LE((S - S.transpose()).norm(), kRoundOff * K.norm());
  EXPECT_LE((S * S - K.transpose() * K).norm(), kRoundOff * (K.transpose() * K).norm());
  // A symmetric positive definite K is its own root.
  EXPECT_LE((symmetric_soft_iron(symmetric_test_K()) - symmetric_test_K()).norm(),
            kRoundOff * symmetric_test_K().norm());
}

// The autopilot files say who named the chip their frame was taken from, in a '#' line both
// formats skip: the device, the operator (magcald's --chip), or nobody (its default), and only
// then, for px4 whose frame differs by driver, that the frame may be wrong. A driver option sets
// the frame itself. The line stays under the 99 bytes ArduPilot's defaults-file loader reads a
// line in (a longer one's rest would be parsed as a parameter).
TEST(AutopilotExports, TheChipLineSaysWhoNamedTheChip) {
  const auto chip_line = [](ChipSource source, ExportFormat format, ExportOptions options = {}) {
    fit::FitResult result;
    result.model = fit::Model::full;
    result.K = symmetric_test_K() * 5;  // DIA near 1: inside ArduPilot's limits
    result.b = Eigen::Vector3d(-6.316, -20.961, -3.862);
    result.field_radius = 48;
    result.target_field = 1;
    result.verdict = fit::Verdict::good;
    ResultContext context;
    context.units = Units::microtesla;
    context.chip = "hmc5883l";
    context.chip_source = source;
    const json j = result_to_json(result, context);
    EXPECT_EQ(j.at("chip_source"), to_string(source));
    const std::string text = render_export(j, format, options);
    const std::size_t at = text.find("# chip: ");
    if (at == std::string::npos) return std::string();
    const std::string line = text.substr(at, text.find('\n', at) - at);
    EXPECT_LT(line.size(), 99u) << line;
    return line;
  };
  EXPECT_EQ(chip_line(ChipSource::device, ExportFormat::px4),
            "# chip: hmc5883l (identified by the device)");
  EXPECT_EQ(chip_line(ChipSource::configured, ExportFormat::px4),
            "# chip: hmc5883l (configured: the device did not identify it)");
  EXPECT_EQ(chip_line(ChipSource::fallback, ExportFormat::px4),
            "# chip: hmc5883l (default: the device did not identify it; the frame may be wrong)");
  EXPECT_EQ(chip_line(ChipSource::unrecorded, ExportFormat::px4),
            "# chip: hmc5883l (configured or default: not recorded; the frame may be wrong)");
  EXPECT_EQ(chip_line(ChipSource::unrecorded, ExportFormat::ardupilot),
            "# chip: hmc5883l (configured or default: not recorded)");
  ExportOptions told;
  told.driver = Driver::hmc5883l;
  EXPECT_EQ(chip_line(ChipSource::fallback, ExportFormat::px4, told),
            "# chip: hmc5883l (default: the device did not identify it)");
  // ArduPilot's drivers share one frame: the chip does not decide it.
  EXPECT_EQ(chip_line(ChipSource::fallback, ExportFormat::ardupilot),
            "# chip: hmc5883l (default: the device did not identify it)");
  EXPECT_EQ(chip_line(ChipSource::device, ExportFormat::ardupilot),
            "# chip: hmc5883l (identified by the device)");
}

}  // namespace
}  // namespace magcal::report
