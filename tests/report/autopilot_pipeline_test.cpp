// The autopilot exports loaded and applied the way each autopilot's own source applies them,
// to raw simulator frames: driver axis change and scale -> rotations -> correction. The
// pipeline below is written from ArduPilot's and PX4's sources (function names at each step),
// not from report/src/exports.cpp, so a frame or unit mistake there shows up here as a wrong
// field direction or a spread |field|.
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Eigenvalues>

#include "magcal/protocol/decoder.hpp"
#include "magcal/report/report.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

// The field direction of the autopilot's output against magcal's calibrated field carried
// into the autopilot's frame; printing 9 digits loses far less than this.
constexpr double kDirectionToleranceDeg = 0.1;
// |field| spread (std / mean) of the autopilot's output against magcal's own.
constexpr double kSpreadTolerance = 1e-6;

// Raw datasheet-axis readings of the simulator's default device, in gauss, and the counts.
struct Capture {
  std::vector<Eigen::Vector3d> gauss;
  std::vector<Eigen::Vector3d> microtesla;  // as the daemon stores them
};

Capture simulate(protocol::Chip chip, std::uint8_t gain_code) {
  sim::SimOptions options;
  options.chip = chip;
  options.gain_code = gain_code;
  options.rate_hz = 0;
  options.count = 600;
  options.seed = 7;
  // The default truth is a 48 uT field on either chip. The QMC5883L's 12000 LSB/G makes its
  // 3.6-count noise tiny; 40 counts (0.33 uT) is about the HMC5883L's share at gain 2.
  if (chip == protocol::Chip::qmc5883l) options.noise_counts = 40;
  sim::BridgeSimulator simulator(options);
  std::vector<std::uint8_t> bytes;
  for (int i = 0; i < 600; ++i) simulator.next_frame(bytes);
  Capture out;
  for (const auto units : {protocol::Units::gauss, protocol::Units::microtesla}) {
    protocol::DecoderOptions decoding;
    decoding.format = protocol::Format::binary;
    decoding.chip = chip;
    decoding.units = units;
    auto decoder = protocol::make_decoder(decoding);
    std::vector<protocol::Sample> samples;
    decoder->feed(bytes.data(), bytes.size(), samples);
    for (const auto& s : samples)
      (units == protocol::Units::gauss ? out.gauss : out.microtesla).emplace_back(s.x, s.y, s.z);
  }
  return out;
}

// --- the autopilots, as their sources do it ----------------------------------------------

// ArduPilot's Vector3::rotate (AP_Math/vector3.cpp) for the orientations tested; PX4's
// rotate_3f (lib/conversion/rotation.cpp) has the same cases for these enum values.
Eigen::Vector3d rotate(int rotation, Eigen::Vector3d v) {
  constexpr double kHalfSqrt2 = 0.70710678118654752;
  double x = v.x(), y = v.y(), z = v.z(), tmp = 0;
  switch (rotation) {
    case 0:  // ROTATION_NONE
      break;
    case 1:  // ROTATION_YAW_45
      tmp = kHalfSqrt2 * (x - y);
      y = kHalfSqrt2 * (x + y);
      x = tmp;
      break;
    case 2:  // ROTATION_YAW_90
      tmp = x;
      x = -y;
      y = tmp;
      break;
    case 8:  // ROTATION_ROLL_180
      y = -y;
      z = -z;
      break;
    case 18:  // ROTATION_ROLL_90_YAW_90
      tmp = z;
      z = y;
      y = -tmp;
      tmp = x;
      x = -y;
      y = tmp;
      break;
    case 24:  // ROTATION_PITCH_90
      tmp = z;
      z = -x;
      x = tmp;
      break;
    default:
      ADD_FAILURE() << "rotation " << rotation << " not written out here";
  }
  return {x, y, z};
}

std::map<std::string, double> parse_params(const std::string& text, bool px4) {
  std::map<std::string, double> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;  // Mission Planner skips '#' lines too
    if (px4) {
      std::istringstream words(line);
      std::string param, set, name;
      double value = 0;
      words >> param >> set >> name >> value;
      EXPECT_EQ(param + set, "paramset") << line;
      out[name] = value;
    } else {
      const auto comma = line.find(',');
      EXPECT_NE(comma, std::string::npos) << line;
      out[line.substr(0, comma)] = std::stod(line.substr(comma + 1));
    }
  }
  return out;
}

// The rotation each ArduPilot backend is probed with (state.rotation, set_rotation in the
// driver's init): Compass::_probe_external_i2c_compasses passes ROTATION_ROLL_180 for an
// external HMC5843 and HAL_COMPASS_QMC5883L_ORIENTATION_EXTERNAL (default ROTATION_ROLL_180)
// for a QMC5883L. An internal compass is probed by the board's hwdef; the export takes
// ROTATION_NONE for it, and so does this model.
int ardupilot_probe_rotation(protocol::Chip chip, bool external) {
  if (!external) return 0;
  switch (chip) {
    case protocol::Chip::hmc5883l:
    case protocol::Chip::qmc5883l:
      return 8;  // ROTATION_ROLL_180
  }
  return 0;
}

// AP_Compass_HMC5843::_read_sample / AP_Compass_QMC5883L::timer, then the external YAW_90,
// AP_Compass_Backend::rotate_field and correct_field. `field_g` in datasheet axes, gauss; the
// chip runs at the gain the ArduPilot driver sets, so counts = gauss * its LSB/G. The HMC5843's
// self-test gain (_scaling, applied in drain_accumulated_samples after correct_field) is left
// out: the calibrator never sees it, so no export can hold it.
Eigen::Vector3d ardupilot_apply(const std::map<std::string, double>& p, protocol::Chip chip,
                                bool external, int orient, const Eigen::Vector3d& field_g) {
  const bool hmc = chip == protocol::Chip::hmc5883l;
  const double lsb_per_gauss = hmc ? 1090 : 3000;             // HMC5883L_GAIN_1_30_GA / QMC 8G
  const double gain_scale = 1000.0 / lsb_per_gauss;           // _gain_scale / range_scale, mG
  const Eigen::Vector3d counts = field_g * lsb_per_gauss;     // rx, ry, rz (datasheet X, Y, Z)
  Eigen::Vector3d mag(-counts.x(), counts.y(), -counts.z());  // _mag_x = -rx, _mag_z = -rz
  mag *= gain_scale;
  if (external) mag = rotate(2, mag);  // is_external: raw_field.rotate(ROTATION_YAW_90)
  // rotate_field: MAG_BOARD_ORIENTATION (ROTATION_NONE on the boards modelled), state.rotation,
  // then external -> COMPASS_ORIENT; internal -> AHRS_ORIENTATION (the same value here)
  mag = rotate(ardupilot_probe_rotation(chip, external), mag);
  mag = rotate(external ? static_cast<int>(p.at("COMPASS_ORIENT")) : orient, mag);
  // correct_field
  mag += Eigen::Vector3d(p.at("COMPASS_OFS_X"), p.at("COMPASS_OFS_Y"), p.at("COMPASS_OFS_Z"));
  const double scale = p.at("COMPASS_SCALE");
  if (scale >= 0.85 && scale <= 1.4) mag *= scale;  // have_scale_factor()
  Eigen::Matrix3d mat;
  mat << p.at("COMPASS_DIA_X"), p.at("COMPASS_ODI_X"), p.at("COMPASS_ODI_Y"),  //
      p.at("COMPASS_ODI_X"), p.at("COMPASS_DIA_Y"), p.at("COMPASS_ODI_Z"),     //
      p.at("COMPASS_ODI_Y"), p.at("COMPASS_ODI_Z"), p.at("COMPASS_DIA_Z");
  return mat * mag;
}

// HMC5883::collect / QMC5883L::RunImpl, then calibration::Magnetometer::Correct:
// _rotation * (_scale * (data - _offset)); the rotation is CAL_MAG0_ROT (external) or the
// board rotation (internal).
Eigen::Vector3d px4_apply(const std::map<std::string, double>& p, protocol::Chip chip,
                          bool external, int orient, const Eigen::Vector3d& field_g) {
  Eigen::Vector3d data;
  if (chip == protocol::Chip::hmc5883l) {
    const double range_scale = 1.0 / 820;  // _range_ga 1.9
    Eigen::Vector3d report = field_g * 820;
    if (!external) {  // sensor_is_onboard
      report.y() = -report.y();
      report.x() = -report.x();
    }
    data = Eigen::Vector3d(-report.y(), report.x(), report.z()) * range_scale;
  } else {
    const Eigen::Vector3d raw = field_g * 12000;  // +-2 G
    data = Eigen::Vector3d(raw.x(), -raw.y(), -raw.z()) / 12000.0;
  }
  const Eigen::Vector3d offset(p.at("CAL_MAG0_XOFF"), p.at("CAL_MAG0_YOFF"), p.at("CAL_MAG0_ZOFF"));
  Eigen::Matrix3d scale;
  scale << p.at("CAL_MAG0_XSCALE"), p.at("CAL_MAG0_XODIAG"), p.at("CAL_MAG0_YODIAG"),  //
      p.at("CAL_MAG0_XODIAG"), p.at("CAL_MAG0_YSCALE"), p.at("CAL_MAG0_ZODIAG"),       //
      p.at("CAL_MAG0_YODIAG"), p.at("CAL_MAG0_ZODIAG"), p.at("CAL_MAG0_ZSCALE");
  const int rotation = external ? static_cast<int>(p.at("CAL_MAG0_ROT")) : orient;
  return rotate(rotation, scale * (data - offset));
}

// magcal's calibrated field of a datasheet-axis reading carried through the same axis changes
// and rotations as the autopilot's pipeline (no correction): where its output should point.
Eigen::Vector3d carried(bool ardupilot, protocol::Chip chip, bool external, int orient,
                        const Eigen::Vector3d& c) {
  Eigen::Vector3d v;
  if (ardupilot) {
    v = Eigen::Vector3d(-c.x(), c.y(), -c.z());
    if (external) v = rotate(2, v);
    return rotate(orient, rotate(ardupilot_probe_rotation(chip, external), v));
  }
  if (chip == protocol::Chip::hmc5883l) {
    v = external ? Eigen::Vector3d(-c.y(), c.x(), c.z()) : Eigen::Vector3d(c.y(), -c.x(), c.z());
  } else {
    v = Eigen::Vector3d(c.x(), -c.y(), -c.z());
  }
  return rotate(orient, v);
}

double spread(const std::vector<Eigen::Vector3d>& fields) {
  double sum = 0, sum2 = 0;
  for (const auto& f : fields) {
    sum += f.norm();
    sum2 += f.squaredNorm();
  }
  const double n = static_cast<double>(fields.size());
  const double mean = sum / n;
  return std::sqrt(std::max(0.0, sum2 / n - mean * mean)) / mean;
}

double angle_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / std::numbers::pi;
}

struct Case {
  ExportFormat format;
  protocol::Chip chip;
  bool external;
  int orient;
  fit::Form form;
};

std::string name_of(const Case& c) {
  return std::string(to_string(c.format)) + " " + protocol::to_string(c.chip) +
         (c.external ? " external" : " internal") + " orient " + std::to_string(c.orient) + " " +
         fit::to_string(c.form);
}

TEST(AutopilotPipeline, EveryDriverFrameAndFormGivesOurFieldInTheAutopilotsFrame) {
  std::map<protocol::Chip, Capture> captures = {
      {protocol::Chip::hmc5883l, simulate(protocol::Chip::hmc5883l, 2)},
      {protocol::Chip::qmc5883l, simulate(protocol::Chip::qmc5883l, 0)}};
  for (const auto& [chip, capture] : captures) ASSERT_GT(capture.microtesla.size(), 500u);

  int cases = 0;
  for (const ExportFormat format : {ExportFormat::ardupilot, ExportFormat::px4}) {
    for (const auto chip : {protocol::Chip::hmc5883l, protocol::Chip::qmc5883l}) {
      for (const bool external : {false, true}) {
        for (const int orient : {0, 1, 2, 8, 18, 24}) {
          for (const auto form : {fit::Form::symmetric, fit::Form::upper}) {
            const Case c{format, chip, external, orient, form};
            SCOPED_TRACE(name_of(c));
            const Capture& capture = captures.at(chip);
            fit::FitOptions fit_options;
            fit_options.model = fit::Model::full;
            fit_options.form = form;
            fit_options.units = Unit::microtesla;
            const fit::FitOutcome outcome = fit::fit_calibration(capture.microtesla, fit_options);
            ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
            const fit::FitResult& r = *outcome.result;
            ResultContext context;
            context.units = Unit::microtesla;
            context.chip = protocol::to_string(chip);
            const json result = result_to_json(r, context);

            ExportOptions options;  // driver from the result's chip
            options.external = external;
            options.orient = orient;
            const std::string text = render_export(result, format, options);
            EXPECT_EQ(text.find("WARNING"), std::string::npos) << text;
            const bool ardupilot = format == ExportFormat::ardupilot;
            const auto params = parse_params(text, !ardupilot);

            // magcal's field: the autopilots take a symmetric matrix, so for the upper form the
            // comparison is with K_sym (the same ellipsoid); the rotation dropped is stated.
            const Eigen::Matrix3d k_sym = symmetric_soft_iron(r.K);
            const double unit_per_ut = ardupilot ? 10.0 : 0.01;  // mG or G per uT
            std::vector<Eigen::Vector3d> ours, theirs;
            double worst_deg = 0, worst_upper_deg = 0;
            for (std::size_t i = 0; i < capture.microtesla.size(); ++i) {
              const Eigen::Vector3d calibrated =
                  k_sym * (capture.microtesla[i] - r.b) * (r.field_radius / r.target_field);
              const Eigen::Vector3d c_upper =
                  r.K * (capture.microtesla[i] - r.b) * (r.field_radius / r.target_field);
              const Eigen::Vector3d field =
                  ardupilot ? ardupilot_apply(params, chip, external, orient, capture.gauss[i])
                            : px4_apply(params, chip, external, orient, capture.gauss[i]);
              const Eigen::Vector3d want = carried(ardupilot, chip, external, orient, calibrated);
              ours.push_back(c_upper);
              theirs.push_back(field);
              worst_deg = std::max(worst_deg, angle_deg(field, want));
              worst_upper_deg =
                  std::max(worst_upper_deg,
                           angle_deg(field, carried(ardupilot, chip, external, orient, c_upper)));
              EXPECT_NEAR(field.norm(), calibrated.norm() * unit_per_ut,
                          1e-5 * calibrated.norm() * unit_per_ut);
            }
            EXPECT_LT(worst_deg, kDirectionToleranceDeg);
            EXPECT_NEAR(spread(theirs), spread(ours), kSpreadTolerance);
            if (form == fit::Form::upper) {
              // What the export says it dropped is what the comparison with K shows.
              const auto at = text.find("carries a rotation of ");
              ASSERT_NE(at, std::string::npos) << text;
              const double stated = std::stod(text.substr(at + 22));
              EXPECT_NEAR(worst_upper_deg, stated, 0.05 + 0.02 * stated);
            }
            std::printf("%-45s spread %.6f (magcal %.6f)  direction error %.2e deg",
                        name_of(c).c_str(), spread(theirs), spread(ours), worst_deg);
            if (form == fit::Form::upper) std::printf("  (vs K itself %.3f deg)", worst_upper_deg);
            std::printf("\n");
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_EQ(cases, 2 * 2 * 2 * 6 * 2);
}

}  // namespace
}  // namespace magcal::report
