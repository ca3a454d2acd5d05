// verify_calibration against the simulator's truth (the thesis's shape in a 48 uT field): the true
// calibration applied to a second rotation lands on the unit sphere; a shifted one does not.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

#include <Eigen/Geometry>

#include "magcal/fit/verify.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"
#include "magcal/sim/simulator.hpp"

namespace {

struct Rotation {
  std::vector<Eigen::Vector3d> samples;
  Eigen::Matrix3d K;
  Eigen::Vector3d b;
  double field_counts = 0;  // the true field's mean radius, counts
};

Rotation simulate(std::uint64_t seed, double noise_counts) {
  magcal::sim::SimOptions options;
  options.seed = seed;
  options.noise_counts = noise_counts;
  magcal::sim::BridgeSimulator simulator(options);
  Rotation out;
  const auto truth = magcal::sim::true_calibration(options.truth, options.chip, options.gain_code,
                                                   magcal::Unit::counts);
  for (int r = 0; r < 3; ++r) {
    out.b[r] = truth.b[r];
    for (int c = 0; c < 3; ++c) out.K(r, c) = truth.K[r][c];
  }
  out.field_counts = truth.field_radius;
  std::vector<std::uint8_t> bytes;
  for (int i = 0; i < 3000; ++i) {
    const auto frame = simulator.next_frame(bytes);
    out.samples.emplace_back(frame.x, frame.y, frame.z);
  }
  return out;
}

}  // namespace

TEST(VerifyCalibration, TheTrueCalibrationPutsASecondRotationOnTheUnitSphere) {
  const Rotation r = simulate(7, 3.6);
  const auto outcome = magcal::fit::verify_calibration(r.samples, r.K, r.b, 1.0);
  ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
  const auto& v = *outcome.result;
  // Noise 3.6 counts against a field of 48 uT = 523 counts: ~0.7 % spread, so 5 % is a
  // bound a true calibration never reaches and a wrong one (below) far exceeds.
  EXPECT_NEAR(v.sphere.radius, 1.0, 0.01);
  EXPECT_LT(v.sphere.center.norm(), 0.01);
  EXPECT_LT(v.sphere.radius_std, 0.05);
  EXPECT_LT(v.residuals.rms, 0.05);
  EXPECT_LE(v.residuals.p95_abs, v.residuals.max_abs);
  EXPECT_GT(v.coverage.fraction, 0.8);
  EXPECT_EQ(v.samples, r.samples.size());
}

TEST(VerifyCalibration, AShiftedOffsetShowsAsACenterOffTheOrigin) {
  const Rotation r = simulate(8, 3.6);
  const Eigen::Vector3d shift(0.24 * r.field_counts, 0, 0);  // a quarter of the field
  const Eigen::Vector3d wrong_b = r.b + shift;
  const auto outcome = magcal::fit::verify_calibration(r.samples, r.K, wrong_b, 1.0);
  ASSERT_TRUE(outcome.ok());
  EXPECT_NEAR(outcome.result->sphere.center.norm(), (r.K * shift).norm(), 0.02);
  EXPECT_GT(outcome.result->residuals.max_abs, 0.15);
}

// Samples in another unit than the calibration's, times 100 (counts read as gauss of uT) or
// 0.01 (the other way): both are field mismatches. At 0.01 the samples land near -K b, whose
// distance from the origin (the hard iron over the field, ~0.9 here) passes by itself: the
// sphere's radius catches it. A shifted hard iron of a quarter of the field is none.
TEST(VerifyCalibration, SamplesInAnotherUnitAreAFieldMismatchAShiftedOffsetIsNot) {
  const Rotation r = simulate(12, 3.6);
  const auto scaled = [&](double factor) {
    std::vector<Eigen::Vector3d> out = r.samples;
    for (Eigen::Vector3d& m : out) m *= factor;
    return magcal::fit::verify_calibration(out, r.K, r.b, 1.0);
  };
  const auto clean = scaled(1);
  ASSERT_TRUE(clean.ok());
  EXPECT_FALSE(clean.result->field_mismatch);
  const auto larger = scaled(100);
  ASSERT_TRUE(larger.ok());
  ASSERT_TRUE(larger.result->field_mismatch);
  EXPECT_GT(larger.result->field_mismatch->radius_ratio, 90);
  const auto smaller = scaled(0.01);
  ASSERT_TRUE(smaller.ok());
  ASSERT_TRUE(smaller.result->field_mismatch);
  EXPECT_LT(smaller.result->field_mismatch->radius_ratio, 0.02);
  EXPECT_GT(smaller.result->field_mismatch->ratio, 0.5);  // the mean radius alone would pass
  const Eigen::Vector3d shift(0.24 * r.field_counts, 0, 0);
  const auto shifted = magcal::fit::verify_calibration(r.samples, r.K, r.b + shift, 1.0);
  ASSERT_TRUE(shifted.ok());
  EXPECT_FALSE(shifted.result->field_mismatch);
}

// A quick re-check held still or turned through a few degrees gives a blob or a patch, whose
// best sphere can be any size: with the true calibration it is no field mismatch.
TEST(VerifyCalibration, ASensorHeldStillOrTurnedALittleIsNoFieldMismatch) {
  const Rotation r = simulate(13, 3.6);
  const Eigen::Matrix3d k_inverse = r.K.inverse();
  std::mt19937 random(5);
  std::normal_distribution<double> noise(0.0, 3.6);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.3, -0.5, 0.8).normalized();
  const Eigen::Vector3d across = axis.unitOrthogonal();
  // Directions within `degrees` of the axis (0: held still), as raw samples with noise.
  const auto cap = [&](double degrees) {
    std::uniform_real_distribution<double> turn(0.0, 2 * M_PI);
    std::uniform_real_distribution<double> tilt(0.0, degrees * M_PI / 180);
    std::vector<Eigen::Vector3d> out;
    for (int i = 0; i < 1000; ++i) {
      const Eigen::Vector3d u =
          Eigen::AngleAxisd(turn(random), axis) * (Eigen::AngleAxisd(tilt(random), across) * axis);
      out.push_back(r.b + k_inverse * u +
                    Eigen::Vector3d(noise(random), noise(random), noise(random)));
    }
    return out;
  };
  for (const double degrees : {0.0, 5.0, 10.0}) {
    const auto outcome = magcal::fit::verify_calibration(cap(degrees), r.K, r.b, 1.0);
    ASSERT_TRUE(outcome.ok()) << degrees;
    EXPECT_FALSE(outcome.result->field_mismatch)
        << degrees << " degrees: sphere radius " << outcome.result->sphere.radius;
  }
}

TEST(VerifyCalibration, RefusesWhatCannotBeVerified) {
  const Rotation r = simulate(9, 3.6);
  EXPECT_EQ(
      magcal::fit::verify_calibration({r.samples.begin(), r.samples.begin() + 3}, r.K, r.b, 1.0)
          .refusal->code,
      "TOO_FEW_SAMPLES");
  EXPECT_EQ(
      magcal::fit::verify_calibration(r.samples, Eigen::Matrix3d::Zero(), r.b, 1.0).refusal->code,
      "BAD_CALIBRATION");
  Eigen::Matrix3d nan_k = r.K;
  nan_k(1, 1) = std::nan("");
  EXPECT_EQ(magcal::fit::verify_calibration(r.samples, nan_k, r.b, 1.0).refusal->code,
            "BAD_CALIBRATION");
  std::vector<Eigen::Vector3d> flat;  // all on the plane z = 0 after calibration
  for (int i = 0; i < 40; ++i) flat.emplace_back(std::cos(i * 0.3), std::sin(i * 0.3), 0.0);
  EXPECT_EQ(magcal::fit::verify_calibration(flat, Eigen::Matrix3d::Identity(),
                                            Eigen::Vector3d::Zero(), 1.0)
                .refusal->code,
            "DEGENERATE_GEOMETRY");
}

TEST(VerificationJson, CarriesTheCalibrationUnchangedAndReadsItBack) {
  const Rotation r = simulate(10, 3.6);
  nlohmann::json stored = {{"units", "counts"},
                           {"calibration",
                            {{"K",
                              {{r.K(0, 0), r.K(0, 1), r.K(0, 2)},
                               {r.K(1, 0), r.K(1, 1), r.K(1, 2)},
                               {r.K(2, 0), r.K(2, 1), r.K(2, 2)}}},
                             {"b", {r.b[0], r.b[1], r.b[2]}},
                             {"target_field", 1.0}}}};
  const auto applied = magcal::report::calibration_from_json(stored);
  EXPECT_TRUE(applied.K.isApprox(r.K));
  EXPECT_TRUE(applied.b.isApprox(r.b));
  EXPECT_EQ(applied.units, magcal::Unit::counts);  // the one reading of "units"
  const auto outcome = magcal::fit::verify_calibration(r.samples, applied.K, applied.b, 1.0);
  ASSERT_TRUE(outcome.ok());
  const nlohmann::json v = magcal::report::verification_to_json(*outcome.result, stored);
  EXPECT_EQ(v["kind"], "verification");
  EXPECT_EQ(v["calibration"], stored["calibration"]);
  EXPECT_EQ(v["units"], "counts");
  EXPECT_TRUE(v["residuals"]["rms"].is_number());
  stored["calibration"]["b"][1] = "x";
  EXPECT_THROW(magcal::report::calibration_from_json(stored), std::invalid_argument);
}

// A result file no fit writes is refused, as a calibration to verify with and as a prior: a K
// that mirrors the field (determinant < 0), a unit magcal does not know, a prior from the offset
// model (no soft iron to keep).
TEST(VerificationJson, RefusesWhatNoFitWrites) {
  const Rotation r = simulate(11, 3.6);
  const auto with_k = [&](const Eigen::Matrix3d& K, const char* units, const char* model) {
    nlohmann::json k = nlohmann::json::array();
    for (int i = 0; i < 3; ++i) k.push_back({K(i, 0), K(i, 1), K(i, 2)});
    return nlohmann::json{{"units", units},
                          {"calibration",
                           {{"model", model},
                            {"K", k},
                            {"K_stddev", {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}},
                            {"b", {r.b[0], r.b[1], r.b[2]}},
                            {"target_field", 1.0}}}};
  };
  const auto message = [](auto&& read) {
    try {
      read();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const Eigen::Matrix3d mirror = r.K * Eigen::Vector3d(1, 1, -1).asDiagonal();
  for (const auto& read : {std::function<void()>([&] {
                             magcal::report::calibration_from_json(with_k(mirror, "uT", "full"));
                           }),
                           std::function<void()>([&] {
                             magcal::report::prior_from_json(with_k(mirror, "uT", "full"));
                           })}) {
    EXPECT_NE(message(read).find("determinant"), std::string::npos);
  }
  EXPECT_NE(message([&] {
              magcal::report::calibration_from_json(with_k(r.K, "parsecs", "full"));
            }).find("'units' \"parsecs\""),
            std::string::npos);
  EXPECT_NE(message([&] {
              magcal::report::prior_from_json(with_k(r.K, "uT", "offset"));
            }).find("offset-model"),
            std::string::npos);
  EXPECT_EQ(message([&] { magcal::report::prior_from_json(with_k(r.K, "uT", "full")); }),
            "accepted");
  EXPECT_EQ(message([&] { magcal::report::calibration_from_json(with_k(r.K, "gauss", "full")); }),
            "accepted");
}
