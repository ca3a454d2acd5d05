// Public captures (testdata/, see their SOURCE.txt) and a sensor turned about one axis only.
#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

const std::string kTestData = MAGCAL_TESTDATA_DIR;

TEST(Captures, BazhinEllipsoidCountsFitGood) {
  const auto samples = testing::load_capture(kTestData + "/bazhin-ellipsoid/mag_out.txt", 0);
  ASSERT_EQ(samples.size(), 347u);
  FitOptions options;
  options.units = FitOptions::Units::counts;
  const auto outcome = fit_calibration(samples, options);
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
