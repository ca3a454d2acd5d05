// Public captures (testdata/, see their SOURCE.txt) and a sensor turned about one axis only.
#include <gtest/gtest.h>

#include <cmath>

#include "bazhin_capture.hpp"
#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

const std::string kTestData = MAGCAL_TESTDATA_DIR;

TEST(Captures, BazhinEllipsoidCountsFitGood) {
  const auto capture = testing::bazhin_capture_fit();
  ASSERT_EQ(capture.samples.size(), testing::kBazhinSamples);
  const FitOutcome& outcome = capture.outcome;
  ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
  const FitResult& r = *outcome.result;
  EXPECT_EQ(r.verdict, Verdict::good);
  EXPECT_EQ(r.model, Model::full);
  // The capture's calibrated radius spread is ~0.021 (its noise over its field radius).
  EXPECT_NEAR(r.verification.radius_std, 0.021, 0.002);
  EXPECT_NEAR(r.verification.radius, 1.0, 2e-3);
  // Calibration removes most of the raw spread.
  EXPECT_LT(r.verification.radius_std, r.uncalibrated.radius_std / r.uncalibrated.radius);
}

TEST(Captures, CkExplorerGaussFitGood) {
  const auto samples = testing::load_capture(kTestData + "/ck-explorer-accmag/acc_mag_log.csv", 3);
  ASSERT_EQ(samples.size(), 12000u);
  FitOptions options;
  options.units = FitOptions::Units::gauss;
  const auto outcome = fit_calibration(samples, options);
  ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
  const FitResult& r = *outcome.result;
  EXPECT_EQ(r.verdict, Verdict::good);
  EXPECT_NEAR(r.verification.radius_std, 0.013, 0.0015);
  // 0.31 G = 31 uT: an Earth field, so no FIELD_OUT_OF_RANGE.
  EXPECT_GT(r.field_radius, 0.22);
  EXPECT_LT(r.field_radius, 0.67);
  for (const auto& issue : r.issues) EXPECT_NE(issue.code, IssueCode::field_out_of_range);
}

TEST(WindVane, OneAxisRotationIsNeverGood) {
  // The field sweeps a cone when the sensor turns about one axis; the third axis of the ellipsoid
  // is not seen. Refusal or `poor` are the only honest answers, for every model.
  const testing::Truth truth;
  const std::vector<Eigen::Vector3d> axes = {{0, 0, 1}, {1, 0, 0}, {1, 2, 3}};
  for (const auto& axis : axes) {
    for (double inclination : {0.0, 60.0}) {
      const auto samples = testing::generate_vane(truth, 2000, 3.0, axis, inclination, 31);
      for (Model model : {Model::automatic, Model::full, Model::diagonal, Model::offset}) {
        FitOptions options;
        options.model = model;
        const auto outcome = fit_calibration(samples, options);
        if (outcome.ok()) {
          EXPECT_EQ(outcome.result->verdict, Verdict::poor)
              << to_string(model) << " axis " << axis.transpose() << " inclination " << inclination;
        } else {
          EXPECT_FALSE(outcome.refusal->message.empty());
        }
      }
    }
  }
}

}  // namespace
}  // namespace magcal::fit

namespace magcal::fit {
namespace {

// A real re-check: 40 deg caps of the ck-explorer capture (its own sensor, its own session)
// against the whole capture's fit as the prior. The capture's errors are correlated in time;
// with jackknife groups that ignored that, three of these caps said PRIOR_MISMATCH with b up to
// 8.7 stddevs off (fit/README.md, "Prior"). The same sensor must agree with itself.
TEST(Captures, CkExplorerCapsAgreeWithTheFullFitWithinTheirStddevs) {
  const auto samples = testing::load_capture(kTestData + "/ck-explorer-accmag/acc_mag_log.csv", 3);
  FitOptions options;
  options.units = FitOptions::Units::gauss;
  const auto full = fit_calibration(samples, options);
  ASSERT_TRUE(full.ok());
  const FitResult& f = *full.result;
  Prior prior;
  prior.K = f.K;
  prior.K_stddev = f.K_stddev;
  prior.target_field = f.target_field;
  prior.noise_sigma = f.noise_sigma;
  // Cap half-angle 40 deg; a cap needs this many samples to be a re-check worth judging.
  const double cos_half = std::cos(40.0 * M_PI / 180.0);
  constexpr std::size_t kMinCapSamples = 1500;
  // 3 stddevs per axis: 12 comparisons of honest figures exceed it with ~3 % odds.
  constexpr double kMaxAbsZ = 3.0;
  int caps = 0;
  const std::vector<Eigen::Vector3d> centres = {{1, 0, 0},  {-1, 0, 0}, {0, 1, 0},
                                                {0, -1, 0}, {0, 0, 1},  {0, 0, -1}};
  for (const Eigen::Vector3d& centre : centres) {
    std::vector<Eigen::Vector3d> cap;  // in time order, as recorded
    for (const auto& m : samples)
      if ((f.K * (m - f.b)).normalized().dot(centre) >= cos_half) cap.push_back(m);
    if (cap.size() < kMinCapSamples) continue;
    ++caps;
    const auto recheck = fit_with_prior(cap, prior, options);
    ASSERT_TRUE(recheck.ok()) << recheck.refusal->message;
    const FitResult& r = *recheck.result;
    for (const auto& issue : r.issues)
      EXPECT_NE(issue.code, IssueCode::prior_mismatch) << "cap " << centre.transpose();
    for (Eigen::Index i = 0; i < 3; ++i)
      EXPECT_LT(std::abs(r.b[i] - f.b[i]), kMaxAbsZ * r.b_stddev[i])
          << "cap " << centre.transpose() << " axis " << i << ": " << cap.size() << " samples";
  }
  // The +x and +y caps hold 2006 and 3353 samples (the others 393-1210); under hash-assigned
  // jackknife groups both said PRIOR_MISMATCH, with b 8.7 and 5.6 stddevs off.
  EXPECT_EQ(caps, 2);
}

}  // namespace
}  // namespace magcal::fit
