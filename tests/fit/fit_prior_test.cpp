// fit_with_prior: a quick re-check from a small rotation keeps K from an earlier full-sphere
// calibration and refits b. Thesis truth; the prior is what fit_calibration made of a full
// sphere, so it carries real (not invented) stddevs.
#include <algorithm>
#include <cmath>
#include <cstdio>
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

// Target: a 30 deg cap with a full-sphere prior, sigma 1, N 1e4: db <= 1 count (median).
constexpr double kPriorCapOffsetTarget = 1.0;
// Honest stddevs: median |z| of b near 0.674; the band allows the scatter of a median of
// 3 * 25 values and the prior's entries taken as independent (conservative).
constexpr double kMedianAbsZMin = 0.4;
constexpr double kMedianAbsZMax = 1.3;
constexpr int kSeeds = 25;

// The prior an earlier fit gives, as `magcal fit --prior RESULT.json` reads it.
Prior prior_of(const FitResult& earlier) {
  Prior prior;
  prior.K = earlier.K;
  prior.K_stddev = earlier.K_stddev;
  prior.target_field = earlier.target_field;
  prior.noise_sigma = earlier.noise_sigma;
  return prior;
}

// A full-sphere fit of `count` samples (sigma 1) of `truth`, as a prior.
Prior prior_from_full_sphere(const Truth& truth, std::uint64_t seed, std::size_t count = 20000) {
  FitOptions options;
  options.model = Model::full;
  const FitOutcome full = fit_calibration(generate_samples(truth, count, 1.0, seed), options);
  EXPECT_TRUE(full.ok());
  return full.ok() ? prior_of(*full.result) : Prior{};
}

std::vector<Eigen::Vector3d> small_cap(const Truth& truth, double half_angle_deg, std::size_t count,
                                       std::uint64_t seed) {
  DirectionSpec directions;
  directions.cap_half_angle_deg = half_angle_deg;
  directions.cap_axis = {1, 1, 0.3};
  return generate_samples(truth, count, 1.0, seed, directions);
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

bool has_issue(const FitResult& r, IssueCode code) {
  return std::any_of(r.issues.begin(), r.issues.end(),
                     [code](const Issue& issue) { return issue.code == code; });
}

TEST(Prior, AThirtyDegreeCapWithAFullSpherePriorFindsTheOffsetWithinOneCount) {
  std::vector<double> db, abs_z;
  int mismatches = 0;
  for (int seed = 0; seed < kSeeds; ++seed) {
    // A new hard-iron offset since the prior (a part was moved), the same soft iron.
    Truth now;
    now.b += Eigen::Vector3d(12.0, -7.5, 4.0);
    const Prior prior = prior_from_full_sphere(Truth{}, 500 + static_cast<std::uint64_t>(seed));
    const auto samples = small_cap(now, 30, 10000, 800 + static_cast<std::uint64_t>(seed));
    const FitOutcome outcome = fit_with_prior(samples, prior, FitOptions{});
    ASSERT_TRUE(outcome.ok()) << "seed " << seed;
    const FitResult& r = *outcome.result;
    db.push_back((r.b - now.b).norm());
    for (int i = 0; i < 3; ++i) abs_z.push_back(std::abs(r.b(i) - now.b(i)) / r.b_stddev(i));
    if (has_issue(r, IssueCode::prior_mismatch)) ++mismatches;
    // |K (m - b)| = 1 on the calibrated samples; the verification sphere is a plain linear fit,
    // whose radius a 30 deg cap biases by ~1 % (the ALS fit behind K is not).
    EXPECT_NEAR(r.verification.radius, 1.0, 0.03);
  }
  std::printf(
      "[prior] 30 deg cap, sigma 1, N 1e4: median db %.3f counts, median |z| %.2f, "
      "mismatch %d/%d\n",
      median(db), median(abs_z), mismatches, kSeeds);
  EXPECT_LE(median(db), kPriorCapOffsetTarget);
  EXPECT_GE(median(abs_z), kMedianAbsZMin);
  EXPECT_LE(median(abs_z), kMedianAbsZMax);
  // A right prior is called stale in at most a few percent of fits (the nested test's level).
  EXPECT_LE(mismatches, 2);
}

// The prior's own error counts: a prior from a session as short as the re-check's (1500
// samples each, full spheres, the same unit) deviates from the truth by as much as the free
// fit's stddev, and a test by the free fit's stddev alone called the unit changed in most fits.
TEST(Prior, APriorAsUncertainAsTheRecheckIsNotCalledStaleOnTheSameUnit) {
  int mismatches = 0;
  int detected = 0;
  for (int seed = 0; seed < kSeeds; ++seed) {
    const Prior prior =
        prior_from_full_sphere(Truth{}, 300 + static_cast<std::uint64_t>(seed), 1500);
    const FitOutcome outcome =
        fit_with_prior(generate_samples(Truth{}, 1500, 1.0, 400 + static_cast<std::uint64_t>(seed)),
                       prior, FitOptions{});
    ASSERT_TRUE(outcome.ok()) << "seed " << seed;
    if (has_issue(*outcome.result, IssueCode::prior_mismatch)) ++mismatches;
    // The same prior on a unit whose soft iron did change (5 % more sensitivity along y) is
    // still called stale: the prior's error widens the test by ~1.4, not by the change.
    Truth changed;
    changed.K = Eigen::Vector3d(1, 1.05, 1).asDiagonal() * Truth{}.K;
    const FitOutcome stale =
        fit_with_prior(generate_samples(changed, 1500, 1.0, 500 + static_cast<std::uint64_t>(seed)),
                       prior, FitOptions{});
    ASSERT_TRUE(stale.ok()) << "seed " << seed;
    if (has_issue(*stale.result, IssueCode::prior_mismatch)) ++detected;
  }
  std::printf(
      "[prior] 1500-sample prior, 1500-sample re-check: mismatch %d/%d, a 5 %% change "
      "detected %d/%d\n",
      mismatches, kSeeds, detected, kSeeds);
  EXPECT_LE(mismatches, 2);
  EXPECT_EQ(detected, kSeeds);
}

TEST(Prior, AFieldOfAnotherStrengthIsFittedAsTheScale) {
  Truth weaker;
  weaker.K = Truth{}.K / 0.8;  // the field is 80 % of the prior's: raw samples shrink
  const Prior prior = prior_from_full_sphere(Truth{}, 41);
  const FitOutcome outcome = fit_with_prior(small_cap(weaker, 45, 10000, 42), prior, FitOptions{});
  ASSERT_TRUE(outcome.ok());
  EXPECT_NEAR(outcome.result->verification.radius, 1.0, 0.03);
  // K^T K (form-independent: the prior is in the symmetric form, the truth upper-triangular).
  EXPECT_LT(testing::relative_q_error(outcome.result->K, weaker.K), 0.02);
  EXPECT_FALSE(has_issue(*outcome.result, IssueCode::prior_mismatch));
}

TEST(Prior, AChangedSoftIronIsDetectedAndReported) {
  int detected = 0;
  for (int seed = 0; seed < 10; ++seed) {
    Truth changed;
    // 15 % more sensitivity along y, 5 % shear: a magnetised part moved next to the sensor.
    Eigen::Matrix3d distortion;
    distortion << 1, 0.05, 0, 0, 1.15, 0, 0, 0, 1;
    changed.K = distortion * Truth{}.K;
    const Prior prior = prior_from_full_sphere(Truth{}, 60 + static_cast<std::uint64_t>(seed));
    const FitOutcome outcome = fit_with_prior(
        small_cap(changed, 60, 10000, 70 + static_cast<std::uint64_t>(seed)), prior, FitOptions{});
    ASSERT_TRUE(outcome.ok());
    if (has_issue(*outcome.result, IssueCode::prior_mismatch)) {
      ++detected;
      EXPECT_EQ(outcome.result->verdict, Verdict::poor);
      // A 60 deg cap covers ~0.30 of the sphere: too little for K without the prior.
      EXPECT_EQ(outcome.result->prior_remedy, PriorRemedy::full_rotation);
    }
  }
  EXPECT_EQ(detected, 10);
}

// A changed soft iron under a full-sphere prior: 30 % more y sensitivity, 5 % shear (a 30 deg
// cap shows 15 % only in 2 of 5 seeds: a cap sees too little of the ellipsoid's shape; 30 % in
// 5 of 5).
Truth changed_soft_iron() {
  Truth changed;
  Eigen::Matrix3d distortion;
  distortion << 1, 0.05, 0, 0, 1.30, 0, 0, 0, 1;
  changed.K = distortion * Truth{}.K;
  return changed;
}

// A session turned through the whole sphere holds what a fit of K needs: the mismatch asks for
// a fit without the prior, and that fit is not short of coverage.
TEST(Prior, AChangedSoftIronOnAFullSphereAsksForAFitWithoutThePrior) {
  const Truth changed = changed_soft_iron();
  const auto samples = generate_samples(changed, 3000, 1.0, 110);
  const FitOutcome outcome = fit_with_prior(samples, prior_from_full_sphere(Truth{}, 111), {});
  ASSERT_TRUE(outcome.ok());
  const FitResult& r = *outcome.result;
  ASSERT_TRUE(has_issue(r, IssueCode::prior_mismatch));
  EXPECT_EQ(r.verdict, Verdict::poor);
  ASSERT_TRUE(r.prior_remedy.has_value());
  EXPECT_EQ(*r.prior_remedy, PriorRemedy::fit_without_prior);
  const auto mismatch = std::find_if(r.issues.begin(), r.issues.end(), [](const Issue& issue) {
    return issue.code == IssueCode::prior_mismatch;
  });
  EXPECT_NE(mismatch->message.find("fit them again without the prior"), std::string::npos)
      << mismatch->message;
  EXPECT_EQ(mismatch->message.find("full rotation"), std::string::npos) << mismatch->message;
  const FitOutcome free = fit_calibration(samples, {});
  ASSERT_TRUE(free.ok());
  EXPECT_FALSE(has_issue(*free.result, IssueCode::low_coverage));
  EXPECT_FALSE(has_issue(*free.result, IssueCode::near_planar));
}

// A short re-check from a 30 deg cap cannot fit K on its own: the mismatch asks for a full
// rotation, as a fit of the cap without the prior would be short of coverage.
TEST(Prior, AChangedSoftIronOnAThirtyDegreeCapAsksForAFullRotation) {
  const Truth changed = changed_soft_iron();
  const auto samples = small_cap(changed, 30, 10000, 120);
  const FitOutcome outcome = fit_with_prior(samples, prior_from_full_sphere(Truth{}, 121), {});
  ASSERT_TRUE(outcome.ok());
  const FitResult& r = *outcome.result;
  ASSERT_TRUE(has_issue(r, IssueCode::prior_mismatch));
  ASSERT_TRUE(r.prior_remedy.has_value());
  EXPECT_EQ(*r.prior_remedy, PriorRemedy::full_rotation);
  const auto mismatch = std::find_if(r.issues.begin(), r.issues.end(), [](const Issue& issue) {
    return issue.code == IssueCode::prior_mismatch;
  });
  EXPECT_NE(mismatch->message.find("calibrate again from a full rotation"), std::string::npos)
      << mismatch->message;
  EXPECT_EQ(mismatch->message.find("without the prior"), std::string::npos) << mismatch->message;
  const FitOutcome free = fit_calibration(samples, {});
  ASSERT_TRUE(free.ok());
  EXPECT_TRUE(has_issue(*free.result, IssueCode::low_coverage));
}

// A prior that still fits leaves no remedy to read.
TEST(Prior, APriorThatFitsHasNoRemedy) {
  const FitOutcome outcome =
      fit_with_prior(small_cap(Truth{}, 30, 10000, 130), prior_from_full_sphere(Truth{}, 131), {});
  ASSERT_TRUE(outcome.ok());
  EXPECT_FALSE(has_issue(*outcome.result, IssueCode::prior_mismatch));
  EXPECT_FALSE(outcome.result->prior_remedy.has_value());
}

// The result's K is the prior's scaled, so its model is the prior's: a diagonal prior's result
// is labelled diagonal (an export reads the label), a full prior's full.
TEST(Prior, TheResultHasThePriorsModel) {
  Truth diagonal;
  diagonal.K = Eigen::Vector3d(1.0 / 300, 1.0 / 250, 1.0 / 280).asDiagonal();
  FitOptions options;
  options.model = Model::diagonal;
  const FitOutcome fitted = fit_calibration(generate_samples(diagonal, 5000, 1.0, 90), options);
  ASSERT_TRUE(fitted.ok());
  ASSERT_EQ(fitted.result->model, Model::diagonal);
  const Prior prior = prior_of(*fitted.result);
  const FitOutcome checked = fit_with_prior(small_cap(diagonal, 60, 3000, 91), prior, FitOptions{});
  ASSERT_TRUE(checked.ok());
  EXPECT_EQ(checked.result->model, Model::diagonal);
  EXPECT_TRUE(checked.result->K.isDiagonal(0));

  const FitOutcome full =
      fit_with_prior(small_cap(Truth{}, 60, 3000, 92), prior_from_full_sphere(Truth{}, 93), {});
  ASSERT_TRUE(full.ok());
  EXPECT_EQ(full.result->model, Model::full);
}

TEST(Prior, ABrokenPriorIsRefused) {
  const auto samples = small_cap(Truth{}, 30, 1000, 3);
  Prior singular;
  singular.K = Eigen::Matrix3d::Zero();
  const FitOutcome outcome = fit_with_prior(samples, singular, FitOptions{});
  ASSERT_FALSE(outcome.ok());
  EXPECT_EQ(outcome.refusal->code, RefusalCode::invalid_option);
  Prior negative;
  negative.K_stddev(0, 0) = -1;
  EXPECT_FALSE(fit_with_prior(samples, negative, FitOptions{}).ok());
  EXPECT_FALSE(fit_with_prior({}, Prior{}, FitOptions{}).ok());
}

TEST(Prior, ATargetFieldThatIsNotAPositiveNumberIsRefusedAsByTheFreeFit) {
  // One check for both fits: the same code and sentence whichever fit the caller asked for.
  const auto samples = small_cap(Truth{}, 30, 1000, 4);
  const Prior prior = prior_from_full_sphere(Truth{}, 5);
  for (const double field : {0.0, -48.0, std::nan(""), HUGE_VAL}) {
    SCOPED_TRACE(field);
    FitOptions options;
    options.field = field;
    const FitOutcome free = fit_calibration(samples, options);
    const FitOutcome with_prior = fit_with_prior(samples, prior, options);
    ASSERT_FALSE(free.ok());
    ASSERT_FALSE(with_prior.ok());
    EXPECT_EQ(with_prior.refusal->code, RefusalCode::invalid_option);
    EXPECT_EQ(with_prior.refusal->code, free.refusal->code);
    EXPECT_EQ(with_prior.refusal->message, free.refusal->message);
  }
}

}  // namespace
}  // namespace magcal::fit
