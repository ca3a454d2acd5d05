// Coverage regions, the verification sphere fit, enum spellings, forms and determinism.
#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::DirectionSpec;
using testing::generate_samples;
using testing::Truth;

TEST(RegionOfDirection, FollowsTheDocumentedIndexing) {
  // Band 0 at z = -1, band 9 at z = +1; sector 0 starts at atan2(y, x) = -pi.
  EXPECT_EQ(region_of_direction({0, 0, -1}) / kCoverageSectors, 0);
  EXPECT_EQ(region_of_direction({0, 0, 1}) / kCoverageSectors, kCoverageBands - 1);
  EXPECT_EQ(region_of_direction({-1, -1e-9, 0}), 5 * kCoverageSectors + 0);
  EXPECT_EQ(region_of_direction({1, 0, 0}), 5 * kCoverageSectors + 5);
  EXPECT_EQ(region_of_direction({0, 1, 0}), 5 * kCoverageSectors + 7);  // +pi/2 -> 0.75 * 10
  // Length does not matter.
  EXPECT_EQ(region_of_direction({3, 4, 2}), region_of_direction({0.3, 0.4, 0.2}));
}

TEST(RegionOfDirection, ZeroOrNonFiniteDirectionHasNoRegion) {
  EXPECT_EQ(region_of_direction({0, 0, 0}), -1);
  EXPECT_EQ(region_of_direction({std::nan(""), 0, 1}), -1);
  EXPECT_EQ(region_of_direction({INFINITY, 0, 1}), -1);
}

TEST(RegionOfDirection, RegionsHaveEqualArea) {
  // Uniform directions fill every region equally: 200000 / 100 = 2000 each, binomial
  // sigma ~ 44; 8 sigma keeps the test exact-seed safe while catching unequal regions
  // (a band of unequal height would be off by 10 % = 200).
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0, 1);
  std::vector<int> counts(kCoverageRegions, 0);
  constexpr int kDirections = 200000;
  for (int i = 0; i < kDirections; ++i) {
    const int region = region_of_direction({normal(rng), normal(rng), normal(rng)});
    ASSERT_GE(region, 0);
    ASSERT_LT(region, kCoverageRegions);
    ++counts[static_cast<std::size_t>(region)];
  }
  for (int c : counts) EXPECT_NEAR(c, 2000, 350);
}

TEST(ComputeCoverage, FullSphereAndCap) {
  const Truth truth;
  const auto full = generate_samples(truth, 20000, 0.0, 1);
  const Coverage all = compute_coverage(full, truth.b, truth.K);
  EXPECT_EQ(all.regions_total, kCoverageRegions);
  EXPECT_EQ(all.regions_hit, kCoverageRegions);
  EXPECT_DOUBLE_EQ(all.fraction, 1.0);
  // A 60 deg cap about +z reaches z = 0.5: the top two and a half bands (25-30 regions).
  const auto cap = generate_samples(truth, 20000, 0.0, 1, {60, {0, 0, 1}});
  const Coverage part = compute_coverage(cap, truth.b, truth.K);
  EXPECT_GE(part.regions_hit, 25);
  EXPECT_LE(part.regions_hit, 30);
  for (int r = 0; r < 4 * kCoverageSectors; ++r)
    EXPECT_FALSE(part.hit[static_cast<std::size_t>(r)]);
}

TEST(FitSphere, RecoversAnExactSphere) {
  std::vector<Eigen::Vector3d> points;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0, 1);
  const Eigen::Vector3d center(10, -20, 30);
  for (int i = 0; i < 500; ++i) {
    points.push_back(center + 5.0 * testing::draw_vector(normal, rng).normalized());
  }
  const auto sphere = fit_sphere(points);
  ASSERT_TRUE(sphere);
  // Noise-free points: only rounding error remains.
  EXPECT_LT((sphere->center - center).norm(), 1e-9);
  EXPECT_NEAR(sphere->radius, 5.0, 1e-9);
  EXPECT_LT(sphere->radius_std, 1e-9);
}

TEST(FitSphere, RefusesTooFewOrFlatSamples) {
  EXPECT_FALSE(fit_sphere({}));
  EXPECT_FALSE(fit_sphere({{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}));
  std::vector<Eigen::Vector3d> flat;
  for (int i = 0; i < 50; ++i) flat.emplace_back(std::cos(i * 0.3), std::sin(i * 0.3), 2.0);
  EXPECT_FALSE(fit_sphere(flat));
  std::vector<Eigen::Vector3d> with_nan = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {std::nan(""), 0, 0}};
  EXPECT_FALSE(fit_sphere(with_nan));
}

// The fit's verification and uncalibrated spheres and its coverage are those of its inliers,
// fitted directly: the fit takes their sums from its own moment sums, not from the samples.
TEST(FitVerification, IsTheSphereFitAndCoverageOfTheInliersThemselves) {
  const Truth truth;
  for (const Model model : {Model::offset, Model::diagonal, Model::full}) {
    for (const double cap : {180.0, 60.0}) {
      SCOPED_TRACE(std::string(to_string(model)) + ", cap " + std::to_string(cap));
      std::vector<Eigen::Vector3d> samples =
          generate_samples(truth, 20000, 2.0, 41, DirectionSpec{cap, {1, 2, 3}});
      testing::add_outliers(samples, 0.02, 230, 42);
      FitOptions options;
      options.model = model;
      const FitOutcome outcome = fit_calibration(samples, options);
      ASSERT_TRUE(outcome.ok());
      const FitResult& r = *outcome.result;
      std::vector<Eigen::Vector3d> raw;
      std::vector<Eigen::Vector3d> calibrated;
      for (std::size_t i = 0; i < samples.size(); ++i) {
        if (!r.inlier[i]) continue;
        raw.push_back(samples[i]);
        calibrated.push_back(r.K * (samples[i] - r.b));
      }
      ASSERT_LT(raw.size(), samples.size() - 100);  // some 400 outliers are not among them
      for (const auto& [fitted, points] :
           {std::pair{r.verification, calibrated}, std::pair{r.uncalibrated, raw}}) {
        const auto direct = fit_sphere(points);
        ASSERT_TRUE(direct);
        EXPECT_LT((fitted.center - direct->center).norm(), 1e-9 * direct->radius);
        EXPECT_NEAR(fitted.radius, direct->radius, 1e-9 * direct->radius);
        EXPECT_NEAR(fitted.radius_std, direct->radius_std, 1e-6 * direct->radius_std);
      }
      const Coverage direct = compute_coverage(raw, r.b, r.K);
      EXPECT_EQ(r.coverage.hit, direct.hit);
      EXPECT_EQ(r.coverage.regions_hit, direct.regions_hit);
    }
  }
}

TEST(Strings, RoundTrip) {
  for (Model m : {Model::offset, Model::diagonal, Model::full, Model::automatic}) {
    EXPECT_EQ(parse_model(to_string(m)), m);
  }
  EXPECT_EQ(parse_model("automatic"), Model::automatic);
  EXPECT_FALSE(parse_model("ellipse"));
  for (Form f : {Form::symmetric, Form::upper}) EXPECT_EQ(parse_form(to_string(f)), f);
  EXPECT_FALSE(parse_form("lower"));
  EXPECT_STREQ(to_string(Verdict::good), "good");
  EXPECT_STREQ(to_string(Verdict::marginal), "marginal");
  EXPECT_STREQ(to_string(Verdict::poor), "poor");
}

TEST(Forms, DescribeTheSameEllipsoid) {
  const Truth truth;
  const auto samples = generate_samples(truth, 3000, 2.0, 11);
  FitOptions options;
  options.model = Model::full;
  options.form = Form::symmetric;
  const auto symmetric = fit_calibration(samples, options);
  options.form = Form::upper;
  const auto upper = fit_calibration(samples, options);
  ASSERT_TRUE(symmetric.ok());
  ASSERT_TRUE(upper.ok());
  const Eigen::Matrix3d S = symmetric.result->K;
  const Eigen::Matrix3d U = upper.result->K;
  // Same A = K^T K up to rounding; b does not depend on the form.
  const Eigen::Matrix3d QS = S.transpose() * S;
  EXPECT_LT((QS - U.transpose() * U).norm() / QS.norm(), 1e-12);
  EXPECT_LT((symmetric.result->b - upper.result->b).norm(), 1e-9);
  EXPECT_LT((S - S.transpose()).norm(), 1e-15 * S.norm() * 10);
  EXPECT_EQ(U(1, 0), 0.0);
  EXPECT_EQ(U(2, 0), 0.0);
  EXPECT_EQ(U(2, 1), 0.0);
  for (int i = 0; i < 3; ++i) EXPECT_GT(U(i, i), 0.0);
  EXPECT_EQ(symmetric.result->form, Form::symmetric);
  EXPECT_EQ(upper.result->form, Form::upper);
}

TEST(FieldOption, ScalesTheCalibratedRadius) {
  const Truth truth;
  const auto samples = generate_samples(truth, 3000, 2.0, 12);
  FitOptions options;
  options.model = Model::full;
  const auto unit = fit_calibration(samples, options);
  options.field = 48.5;
  const auto scaled = fit_calibration(samples, options);
  ASSERT_TRUE(unit.ok());
  ASSERT_TRUE(scaled.ok());
  EXPECT_LT((scaled.result->K - 48.5 * unit.result->K).norm(), 1e-12 * scaled.result->K.norm());
  EXPECT_DOUBLE_EQ(scaled.result->target_field, 48.5);
  // radius of calibrated samples ~ target; noise 2 counts on ~240 counts is ~0.8 %.
  EXPECT_NEAR(scaled.result->verification.radius, 48.5, 0.05);
  EXPECT_EQ(scaled.result->b, unit.result->b);
}

TEST(Determinism, SameInputGivesIdenticalResults) {
  const Truth truth;
  auto samples = generate_samples(truth, 5000, 3.0, 13);
  testing::add_outliers(samples, 0.02, 240, 13);
  FitOptions options;
  const auto first = fit_calibration(samples, options);
  const auto second = fit_calibration(samples, options);
  ASSERT_TRUE(first.ok());
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(first.result->K, second.result->K);
  EXPECT_EQ(first.result->b, second.result->b);
  EXPECT_EQ(first.result->K_stddev, second.result->K_stddev);
  EXPECT_EQ(first.result->b_stddev, second.result->b_stddev);
  EXPECT_EQ(first.result->noise_sigma, second.result->noise_sigma);
  EXPECT_EQ(first.result->inlier, second.result->inlier);
  EXPECT_EQ(first.result->verdict, second.result->verdict);
}

// Every verdict rule leaves its measured value and limits in FitResult::checks (what the live
// fit shows beside each figure); the failing checks are exactly the rule issues of the verdict.
TEST(QualityChecks, EveryRuleLeavesItsValueAndTheFailingOnesAreTheIssues) {
  const Truth truth;
  for (const double cap_deg : {180.0, 30.0}) {
    SCOPED_TRACE(cap_deg);
    DirectionSpec directions;
    directions.cap_half_angle_deg = cap_deg;
    const auto samples = generate_samples(truth, 2000, 0.5, 31, directions);
    const FitOutcome outcome = fit_calibration(samples, FitOptions{});
    ASSERT_TRUE(outcome.ok());
    const FitResult& r = *outcome.result;
    // Units unknown: the field-range rule has no value and is left out; the other six remain.
    ASSERT_EQ(r.checks.size(), 6U);
    std::vector<std::string> failing;
    for (const QualityCheck& check : r.checks) {
      EXPECT_EQ(check.pass, check.smaller_is_worse ? !(check.value < check.marginal)
                                                   : !(check.value > check.marginal));
      if (!check.pass) failing.push_back(to_string(check.code));
      if (check.code == IssueCode::low_coverage) {
        EXPECT_TRUE(check.smaller_is_worse);
        EXPECT_DOUBLE_EQ(check.value, r.coverage.fraction);
        EXPECT_DOUBLE_EQ(check.marginal, 0.50);  // fit/README.md, "Verdict"
        ASSERT_TRUE(check.poor.has_value());
        EXPECT_DOUBLE_EQ(*check.poor, 0.25);
      }
      if (check.code == IssueCode::ill_conditioned) {
        EXPECT_FALSE(check.poor.has_value());
      }
    }
    std::vector<std::string> issues;
    for (const Issue& issue : r.issues)
      if (issue.code != IssueCode::model_reduced && issue.code != IssueCode::prior_mismatch)
        issues.push_back(to_string(issue.code));
    EXPECT_EQ(failing, issues);
    if (cap_deg == 180.0) {
      EXPECT_EQ(r.verdict, Verdict::good);
    } else {
      EXPECT_NE(std::find(failing.begin(), failing.end(), "LOW_COVERAGE"), failing.end());
    }
  }
}

}  // namespace
}  // namespace magcal::fit
