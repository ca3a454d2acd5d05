// Bad input gets a refusal that names the problem; no result ever holds NaN or Inf.
#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::generate_samples;
using testing::Truth;

void expect_refusal(const FitOutcome& outcome, const std::string& code, const std::string& words) {
  ASSERT_FALSE(outcome.ok());
  ASSERT_TRUE(outcome.refusal);
  EXPECT_STREQ(to_string(outcome.refusal->code), code.c_str());
  EXPECT_NE(outcome.refusal->message.find(words), std::string::npos) << outcome.refusal->message;
}

TEST(Refusal, NoSamples) {
  expect_refusal(fit_calibration({}, FitOptions{}), "TOO_FEW_SAMPLES", "got 0 samples");
}

TEST(Refusal, ThreeSamples) {
  FitOptions options;
  options.model = Model::full;
  expect_refusal(fit_calibration({{1, 2, 3}, {4, 5, 6}, {7, 8, 10}}, options), "TOO_FEW_SAMPLES",
                 "needs at least 24");
}

TEST(Refusal, EachModelStatesItsMinimum) {
  const auto samples = generate_samples(Truth{}, 30, 1.0, 1);
  for (Model model : {Model::offset, Model::diagonal, Model::full, Model::automatic}) {
    const std::size_t needed = min_samples(model);
    const std::vector<Eigen::Vector3d> few(
        samples.begin(), samples.begin() + static_cast<std::ptrdiff_t>(needed - 1));
    FitOptions options;
    options.model = model;
    expect_refusal(fit_calibration(few, options), "TOO_FEW_SAMPLES", std::to_string(needed));
    const std::vector<Eigen::Vector3d> enough(
        samples.begin(), samples.begin() + static_cast<std::ptrdiff_t>(needed));
    EXPECT_TRUE(fit_calibration(enough, options).ok()) << to_string(model);
  }
}

TEST(Refusal, NanAndInfNameTheSample) {
  auto samples = generate_samples(Truth{}, 200, 1.0, 2);
  samples[4].y() = std::numeric_limits<double>::quiet_NaN();
  expect_refusal(fit_calibration(samples, FitOptions{}), "NON_FINITE_INPUT", "sample 5");
  samples[4].y() = 1;
  samples[120].z() = -std::numeric_limits<double>::infinity();
  expect_refusal(fit_calibration(samples, FitOptions{}), "NON_FINITE_INPUT", "sample 121");
}

TEST(Refusal, Collinear) {
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 100; ++i)
    line.push_back(Eigen::Vector3d(1, 2, 3) * i + Eigen::Vector3d(4, 5, 6));
  expect_refusal(fit_calibration(line, FitOptions{}), "DEGENERATE_GEOMETRY", "line");
}

TEST(Refusal, Coplanar) {
  std::vector<Eigen::Vector3d> plane;
  const Eigen::Vector3d u = Eigen::Vector3d(1, 1, 0).normalized();
  const Eigen::Vector3d v = Eigen::Vector3d(0, 0.6, 0.8);
  for (int i = 0; i < 300; ++i) {
    const double a = 0.05 * i;
    plane.push_back(Eigen::Vector3d(-60, 200, 30) + 250 * std::cos(a) * u + 210 * std::sin(a) * v);
  }
  expect_refusal(fit_calibration(plane, FitOptions{}), "DEGENERATE_GEOMETRY", "plane");
  EXPECT_EQ(fit_calibration(plane, FitOptions{}).refusal->message.find("reading"),
            std::string::npos);
}

// A dead y axis reads a constant: the samples lie in the plane y = const, and the refusal names
// the axis instead of only asking for more turning. A plane that is no axis plane names none.
TEST(Refusal, APlaneAlongASensorAxisNamesTheAxis) {
  auto samples = generate_samples(Truth{}, 300, 1.0, 4);
  for (Eigen::Vector3d& m : samples) m.y() = 17;
  FitOptions options;
  expect_refusal(fit_calibration(samples, options), "DEGENERATE_GEOMETRY",
                 "in a plane, and the y reading hardly changes");
  for (Eigen::Vector3d& m : samples) m.x() = -40;
  expect_refusal(fit_calibration(samples, options), "DEGENERATE_GEOMETRY",
                 "on a line, and the x and y readings hardly change");
}

TEST(Refusal, AllTheSamePoint) {
  const std::vector<Eigen::Vector3d> same(100, Eigen::Vector3d(3, 4, 5));
  expect_refusal(fit_calibration(same, FitOptions{}), "DEGENERATE_GEOMETRY", "same point");
}

// Samples out of the magnitudes the fit takes (a spread of 1e-30 to values of 1e30) are no
// single point and no numerical failure: the refusal says so and that other units help. Just
// inside those bounds the same sphere is calibrated.
TEST(Refusal, MagnitudesOutOfRangeSaySoAndNameTheUnits) {
  const auto sphere = generate_samples(Truth{}, 200, 1.0, 3);
  const auto scaled = [&sphere](double factor) {
    std::vector<Eigen::Vector3d> out;
    for (const Eigen::Vector3d& m : sphere) out.push_back(m * factor);
    return out;
  };
  for (double factor : {1e305, 1e200, 1e40}) {
    expect_refusal(fit_calibration(scaled(factor), FitOptions{}), "DEGENERATE_GEOMETRY",
                   "give them in smaller units");
  }
  for (double factor : {1e-300, 1e-160, 1e-40}) {
    expect_refusal(fit_calibration(scaled(factor), FitOptions{}), "DEGENERATE_GEOMETRY",
                   "give them in larger units");
  }
  for (double factor : {1e-25, 1e25}) {
    EXPECT_TRUE(fit_calibration(scaled(factor), FitOptions{}).ok()) << factor;
  }
}

TEST(Refusal, HyperboloidIsNotAnEllipsoid) {
  // x^2 + y^2 - z^2 = 1: a quadric, but no ellipsoid.
  std::vector<Eigen::Vector3d> hyperboloid;
  for (int i = 0; i < 40; ++i) {
    for (int j = 0; j < 40; ++j) {
      const double t = -1.5 + 3.0 * i / 39.0;
      const double a = 2 * std::numbers::pi * j / 40.0;
      hyperboloid.emplace_back(std::cosh(t) * std::cos(a), std::cosh(t) * std::sin(a),
                               std::sinh(t));
    }
  }
  FitOptions options;
  options.model = Model::full;
  expect_refusal(fit_calibration(hyperboloid, options), "NOT_AN_ELLIPSOID", "not an ellipsoid");
}

TEST(Refusal, NonPositiveTargetField) {
  FitOptions options;
  options.field = -1.0;
  expect_refusal(fit_calibration(generate_samples(Truth{}, 100, 1.0, 3), options), "INVALID_OPTION",
                 "positive");
}

bool all_finite(const FitResult& r) {
  bool ok = r.K.allFinite() && r.b.allFinite() && r.K_stddev.allFinite() && r.b_stddev.allFinite();
  for (double x : {r.field_radius, r.field_radius_stddev, r.target_field, r.verification.radius,
                   r.verification.radius_std, r.uncalibrated.radius, r.uncalibrated.radius_std,
                   r.noise_sigma, r.relative_stddev, r.condition_number, r.coverage.fraction}) {
    ok = ok && std::isfinite(x);
  }
  return ok && r.verification.center.allFinite() && r.uncalibrated.center.allFinite();
}

TEST(NeverNaN, RandomAndDegenerateInputs) {
  // Many shapes of nonsense: every outcome is a refusal with a code and a message, or a result
  // whose every number is finite and whose fields agree with each other.
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> uniform(-1, 1);
  std::uniform_int_distribution<int> count_of(0, 80);
  std::normal_distribution<double> normal(0, 1);
  int results = 0;
  int refusals = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const int kind = trial % 8;
    const auto count = static_cast<std::size_t>(count_of(rng));
    const double magnitude = std::pow(10.0, 12 * uniform(rng));  // 1e-12 ... 1e12
    std::vector<Eigen::Vector3d> samples;
    for (std::size_t i = 0; i < count; ++i) {
      Eigen::Vector3d p = testing::draw_vector(uniform, rng);
      switch (kind) {
        case 0:  // uniform box
          break;
        case 1:  // nearly flat
          p.z() *= 1e-6;
          break;
        case 2:  // nearly a line
          p.y() = p.x() + 1e-7 * p.y();
          p.z() = 2 * p.x() + 1e-7 * p.z();
          break;
        case 3:  // few distinct points repeated
          p = Eigen::Vector3d(static_cast<double>(i % 3), static_cast<double>(i % 2), 0.5);
          break;
        case 4:  // noisy sphere
          p = testing::draw_vector(normal, rng).normalized() + 0.3 * p;
          break;
        case 5:  // clustered with a few far points
          p *= i % 10 == 0 ? 1e3 : 1e-3;
          break;
        case 6:  // integers near zero (quantised, low-resolution sensor)
          p = (p * 2).array().round();
          break;
        default:  // huge offset, small sphere
          p = Eigen::Vector3d(1e6, -1e6, 1e6) + testing::draw_vector(normal, rng).normalized();
          break;
      }
      samples.push_back(magnitude * p);
    }
    FitOptions options;
    options.model = static_cast<Model>(trial % 4);
    options.form = trial % 2 ? Form::upper : Form::symmetric;
    const FitOutcome outcome = fit_calibration(samples, options);
    ASSERT_NE(outcome.result.has_value(), outcome.refusal.has_value());
    if (outcome.ok()) {
      ++results;
      const FitResult& r = *outcome.result;
      EXPECT_TRUE(all_finite(r)) << "trial " << trial;
      EXPECT_EQ(r.inlier.size(), samples.size());
      EXPECT_EQ(r.samples_used + r.outliers, r.samples_total);
      EXPECT_NE(r.model, Model::automatic);
      EXPECT_GE(r.coverage.fraction, 0.0);
      EXPECT_LE(r.coverage.fraction, 1.0);
    } else {
      ++refusals;
      EXPECT_STRNE(to_string(outcome.refusal->code), "UNKNOWN");
      EXPECT_FALSE(outcome.refusal->message.empty());
    }
  }
  // The mix must exercise both paths.
  EXPECT_GT(results, 20);
  EXPECT_GT(refusals, 20);
}

}  // namespace
}  // namespace magcal::fit
