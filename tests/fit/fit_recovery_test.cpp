// Known-truth recovery for every model and both forms, the thesis table, outliers, and the
// automatic model rule.
#include <gtest/gtest.h>

#include <regex>
#include <utility>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::generate_samples;
using testing::relative_q_error;
using testing::symmetric_form;
using testing::Truth;

// Recovery runs: N = 5000 samples, sigma = 2 counts on a field of ~240 counts.
constexpr std::size_t kRecoverySamples = 5000;
constexpr double kRecoveryNoise = 2.0;
// Statistical error of b per axis is about sigma * sqrt(3 / N) = 0.05 counts; 0.3 counts is
// six of those, so the test fails only for a real bias.
constexpr double kRecoveryOffsetTolerance = 0.3;
// Relative error of K^T K entries is about 2 sigma / R * sqrt(5 / N) ~ 5e-4; 3e-3 is six of those.
constexpr double kRecoveryShapeTolerance = 3e-3;

Truth sphere_truth() {
  Truth t;
  t.K = Eigen::Matrix3d::Identity() / 240.0;
  t.b = Eigen::Vector3d(120, -35, 60);
  return t;
}

Truth diagonal_truth() {
  Truth t;
  t.K = Eigen::Vector3d(1 / 250.0, 1 / 215.0, 1 / 190.0).asDiagonal();
  t.b = Eigen::Vector3d(-80, 150, 20);
  return t;
}

struct RecoveryCase {
  const char* name;
  Truth truth;
  Model model;
  Form form;
};

class Recovery : public ::testing::TestWithParam<RecoveryCase> {};

TEST_P(Recovery, RecoversKnownTruth) {
  const RecoveryCase& c = GetParam();
  const auto samples = generate_samples(c.truth, kRecoverySamples, kRecoveryNoise, 21);
  FitOptions options;
  options.model = c.model;
  options.form = c.form;
  const FitOutcome outcome = fit_calibration(samples, options);
  ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
  const FitResult& r = *outcome.result;
  EXPECT_NE(r.model, Model::automatic);
  EXPECT_LT((r.b - c.truth.b).norm(), kRecoveryOffsetTolerance);
  EXPECT_LT(relative_q_error(r.K, c.truth.K), kRecoveryShapeTolerance);
  // The K entries themselves, in the requested form (truth's upper form is its Cholesky factor).
  const Eigen::Matrix3d expected =
      c.form == Form::symmetric
          ? symmetric_form(c.truth.K)
          : Eigen::Matrix3d(
                Eigen::LLT<Eigen::Matrix3d>(c.truth.K.transpose() * c.truth.K).matrixU());
  EXPECT_LT((r.K - expected).norm() / expected.norm(), kRecoveryShapeTolerance);
  // Reduced models are exactly reduced.
  if (r.model == Model::offset) {
    EXPECT_NEAR(r.K(0, 1), 0.0, 1e-15);
    EXPECT_NEAR(r.K(0, 0), r.K(2, 2), 1e-15);
  }
  if (r.model == Model::diagonal) {
    EXPECT_NEAR(r.K(0, 2), 0.0, 1e-15);
  }
  // Noise estimate: sigma^2 is estimated to ~1/sqrt(N) relative; 5 % covers it.
  EXPECT_NEAR(r.noise_sigma, kRecoveryNoise, 0.05 * kRecoveryNoise);
  EXPECT_EQ(r.verdict, Verdict::good);
  EXPECT_EQ(r.outliers, 0u);
  EXPECT_NEAR(r.verification.radius, 1.0, 1e-3);
  EXPECT_LT(r.verification.center.norm(), 2e-3);
}

INSTANTIATE_TEST_SUITE_P(
    ModelsAndForms, Recovery,
    ::testing::Values(
        RecoveryCase{"offset_symmetric", sphere_truth(), Model::offset, Form::symmetric},
        RecoveryCase{"offset_upper", sphere_truth(), Model::offset, Form::upper},
        RecoveryCase{"diagonal_symmetric", diagonal_truth(), Model::diagonal, Form::symmetric},
        RecoveryCase{"diagonal_upper", diagonal_truth(), Model::diagonal, Form::upper},
        RecoveryCase{"full_symmetric", Truth{}, Model::full, Form::symmetric},
        RecoveryCase{"full_upper", Truth{}, Model::full, Form::upper},
        RecoveryCase{"auto_symmetric", Truth{}, Model::automatic, Form::symmetric},
        RecoveryCase{"auto_upper", Truth{}, Model::automatic, Form::upper},
        RecoveryCase{"auto_on_sphere", sphere_truth(), Model::automatic, Form::symmetric}),
    [](const ::testing::TestParamInfo<RecoveryCase>& param_info) { return param_info.param.name; });

TEST(Recovery, ExactDataIsRecoveredExactly) {
  // Noise-free samples: ALS finds sigma^2 = 0 and the answer to rounding error.
  const Truth truth;
  const auto samples = generate_samples(truth, 500, 0.0, 22);
  FitOptions options;
  options.model = Model::full;
  options.form = Form::upper;
  const auto outcome = fit_calibration(samples, options);
  ASSERT_TRUE(outcome.ok());
  EXPECT_LT((outcome.result->K - truth.K).norm() / truth.K.norm(), 1e-9);
  EXPECT_LT((outcome.result->b - truth.b).norm(), 1e-6);
  EXPECT_LT(outcome.result->noise_sigma, 1e-5);
  EXPECT_EQ(outcome.result->outliers, 0u);
}

// The thesis table: K_m, b_m, sigma ~ 3.6 counts, upper form. The thesis does not give its sample
// count; N = 2000 is a few minutes of hand turning at the HMC5883L's 15 Hz default rate.
constexpr std::size_t kThesisSamples = 2000;
constexpr double kThesisNoise = 3.6;
constexpr double kThesisKTolerance = 0.01;      // "K_m within 1 %" (relative, Frobenius)
constexpr double kThesisOffsetTolerance = 0.5;  // counts
// Calibrated radius spread = noise / field radius = 3.6 counts * |K| ~ 3.6 * 4.3e-3 = 0.0155.
constexpr double kThesisRadiusStd = 0.0155;
constexpr double kThesisRadiusStdTolerance = 0.0015;

TEST(Thesis, TableIsReproduced) {
  const Truth truth;  // K_m and b_m
  FitOptions options;
  options.form = Form::upper;
  for (std::uint64_t seed : {1u, 2u, 3u, 4u, 5u}) {
    const auto samples = generate_samples(truth, kThesisSamples, kThesisNoise, seed);
    const auto outcome = fit_calibration(samples, options);
    ASSERT_TRUE(outcome.ok());
    const FitResult& r = *outcome.result;
    EXPECT_EQ(r.model, Model::full);
    EXPECT_EQ(r.verdict, Verdict::good);
    EXPECT_LT((r.K - truth.K).norm() / truth.K.norm(), kThesisKTolerance) << "seed " << seed;
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(r.K(i, i), truth.K(i, i), kThesisKTolerance * truth.K(i, i));
    }
    EXPECT_LT((r.b - truth.b).norm(), kThesisOffsetTolerance) << "seed " << seed;
    // Verification: centre ~ 0, radius ~ 1 (within the noise of a 2000-sample sphere fit).
    EXPECT_LT(r.verification.center.norm(), 3e-3);
    EXPECT_NEAR(r.verification.radius, 1.0, 2e-3);
    EXPECT_NEAR(r.verification.radius_std, kThesisRadiusStd, kThesisRadiusStdTolerance);
    EXPECT_NEAR(r.noise_sigma, kThesisNoise, 0.1 * kThesisNoise);
  }
}

TEST(Outliers, GrossOutliersAreRejectedAndDoNotMoveTheAnswer) {
  const Truth truth;
  const auto clean = generate_samples(truth, kRecoverySamples, kRecoveryNoise, 23);
  FitOptions options;
  options.model = Model::full;
  const auto reference = fit_calibration(clean, options);
  ASSERT_TRUE(reference.ok());
  for (double share : {0.02, 0.05}) {
    auto samples = clean;
    const auto injected = testing::add_outliers(samples, share, 240.0, 24);
    const auto outcome = fit_calibration(samples, options);
    ASSERT_TRUE(outcome.ok());
    const FitResult& r = *outcome.result;
    // Every injected outlier that really lies off the ellipsoid (> 10 sigma; a sample pushed
    // along the surface can land back on it and is harmless) is found. At 5 sigma the threshold
    // drops ~6e-7 of good samples, so at most a few extra.
    std::size_t far_off = 0;
    for (std::size_t index : injected) {
      const double distance =
          std::abs((truth.K * (samples[index] - truth.b)).norm() - 1.0) * 233.0;  // counts
      if (distance > 10 * kRecoveryNoise) {
        ++far_off;
        EXPECT_FALSE(r.inlier[index]) << index;
      }
    }
    EXPECT_GE(far_off, injected.size() * 8 / 10);  // most outliers are gross
    EXPECT_GE(r.outliers, far_off);
    EXPECT_LE(r.outliers, injected.size() + 3);
    // The answer is that of the clean data to well within its own statistical error.
    EXPECT_LT((r.b - reference.result->b).norm(), 0.05);
    EXPECT_LT(relative_q_error(r.K, reference.result->K), 3e-4);
    EXPECT_EQ(r.verdict, Verdict::good);
  }
}

TEST(Outliers, CanBeSwitchedOff) {
  const Truth truth;
  auto samples = generate_samples(truth, 2000, 2.0, 25);
  testing::add_outliers(samples, 0.02, 240.0, 25);
  FitOptions options;
  options.model = Model::full;
  options.reject_outliers = false;
  const auto outcome = fit_calibration(samples, options);
  ASSERT_TRUE(outcome.ok());
  EXPECT_EQ(outcome.result->outliers, 0u);
  EXPECT_EQ(outcome.result->samples_used, samples.size());
}

TEST(AutomaticModel, ReducesWhenTooFewSamplesForTheFullModel) {
  const Truth truth;
  const auto samples = generate_samples(truth, min_samples(Model::full) - 1, 1.0, 26);
  const auto outcome = fit_calibration(samples, FitOptions{});
  ASSERT_TRUE(outcome.ok());
  EXPECT_NE(outcome.result->model, Model::full);
  bool reduced = false;
  for (const auto& issue : outcome.result->issues)
    reduced |= issue.code == IssueCode::model_reduced;
  EXPECT_TRUE(reduced);
}

TEST(AutomaticModel, KeepsTheFullModelWhenTheSimplerOnesFitWorse) {
  // A 45 deg cap leaves the full model's extra parameters weakly determined, but a sphere would
  // need visibly more noise to explain the samples: auto must not hand out the biased sphere.
  const Truth truth;
  const auto samples = generate_samples(truth, 20000, 2.0, 27, {45, {0, 1, 0}});
  const auto outcome = fit_calibration(samples, FitOptions{});
  ASSERT_TRUE(outcome.ok());
  EXPECT_EQ(outcome.result->model, Model::full);
  EXPECT_NE(outcome.result->verdict, Verdict::good);  // 24 % coverage
}

TEST(Verdict, FieldOutOfRangeForKnownUnits) {
  Truth truth;
  truth.K = Eigen::Matrix3d::Identity() / 48.0;  // 48 uT: a plausible Earth field
  truth.b = Eigen::Vector3d(5, -3, 2);
  const auto samples = generate_samples(truth, 2000, 0.2, 28);
  FitOptions options;
  options.units = FitOptions::Units::microtesla;
  const auto plausible = fit_calibration(samples, options);
  ASSERT_TRUE(plausible.ok());
  EXPECT_EQ(plausible.result->verdict, Verdict::good);
  options.units = FitOptions::Units::gauss;  // 48 G: far outside Earth's field
  const auto implausible = fit_calibration(samples, options);
  ASSERT_TRUE(implausible.ok());
  ASSERT_FALSE(implausible.result->issues.empty());
  EXPECT_EQ(implausible.result->issues.front().code, IssueCode::field_out_of_range);
  EXPECT_EQ(implausible.result->verdict, Verdict::marginal);
}

// The message speaks the fit's unit, the field and Earth's range alike, never uT beside gauss.
// The field is 48 units (+- noise), printed to 0.1 uT's resolution in the unit.
TEST(Verdict, FieldOutOfRangeIsWordedInTheFitsUnit) {
  Truth truth;
  truth.K = Eigen::Matrix3d::Identity() / 48.0;
  truth.b = Eigen::Vector3d(5, -3, 2);
  const auto samples = generate_samples(truth, 2000, 0.2, 28);
  const std::pair<FitOptions::Units, const char*> cases[] = {
      {FitOptions::Units::gauss,
       R"(the fitted field is 4[78]\.\d{3} gauss, outside Earth's 0\.22-0\.67 gauss: .*)"},
      {FitOptions::Units::milligauss,
       R"(the fitted field is 4[78] mG, outside Earth's 220-670 mG: .*)"},
  };
  for (const auto& [units, pattern] : cases) {
    FitOptions options;
    options.units = units;
    const auto outcome = fit_calibration(samples, options);
    ASSERT_TRUE(outcome.ok());
    ASSERT_FALSE(outcome.result->issues.empty());
    const Issue& issue = outcome.result->issues.front();
    EXPECT_EQ(issue.code, IssueCode::field_out_of_range);
    EXPECT_TRUE(std::regex_match(issue.message, std::regex(pattern))) << issue.message;
  }
}

TEST(Verdict, HighResidualMakesTheVerdictWorse) {
  const Truth truth;
  // 30 counts of noise on ~240 counts: calibrated radius spread ~0.12 > the poor threshold 0.10.
  const auto samples = generate_samples(truth, 3000, 30.0, 29);
  const auto outcome = fit_calibration(samples, FitOptions{});
  ASSERT_TRUE(outcome.ok());
  bool high = false;
  for (const auto& issue : outcome.result->issues) high |= issue.code == IssueCode::high_residual;
  EXPECT_TRUE(high);
  EXPECT_EQ(outcome.result->verdict, Verdict::poor);
}

}  // namespace
}  // namespace magcal::fit
