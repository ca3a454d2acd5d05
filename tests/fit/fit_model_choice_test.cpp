// The automatic model choice on partial rotations: a simpler model is taken only when it agrees
// with the richer model within the richer model's uncertainty, and the stddevs then reported
// still cover the error. Caps about tilted axes, thesis truth (K with off-diagonal terms, so
// the sphere and the axis-aligned ellipsoid are wrong models that a small cap can hide).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::DirectionSpec;
using testing::generate_samples;
using testing::Truth;

// Honest stddevs give z = error / stddev ~ N(0, 1), median |z| = 0.674. The band allows the
// scatter of a median of 3 * seeds values (~10 % at 27 values) and a jackknife that is mildly
// conservative on small caps, but not a stddev that hides a bias (the sphere model on a 30 deg
// cap had median |z| ~ 600) nor one inflated tenfold.
constexpr double kMedianAbsZMin = 0.45;
constexpr double kMedianAbsZMax = 1.3;

struct CapCase {
  double half_angle_deg;
  Eigen::Vector3d axis;
  double sigma;
  std::size_t samples;
  int seeds;
};

// Three tilted axes, each cap at each noise level, N = 1e3, 1e4 and 1e5 (fewer seeds where each
// fit costs more).
std::vector<CapCase> cases() {
  const Eigen::Vector3d axes[] = {{1, 1, 0.3}, {-1, 0.5, -2}, {0.3, -1, 1}};
  std::vector<CapCase> out;
  int which = 0;
  for (double angle : {30.0, 45.0, 60.0}) {
    for (double sigma : {1.0, 3.0}) {
      for (std::size_t n : {std::size_t{1000}, std::size_t{10000}, std::size_t{100000}}) {
        const int seeds = n >= 100000 ? 9 : (n >= 10000 ? 21 : 41);
        out.push_back({angle, axes[which++ % 3], sigma, n, seeds});
      }
    }
  }
  return out;
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

TEST(ModelChoice, AutoOnSmallCapsReportsStddevsThatCoverTheOffsetError) {
  for (const CapCase& c : cases()) {
    std::vector<double> abs_z;
    int reduced = 0;
    for (int seed = 0; seed < c.seeds; ++seed) {
      DirectionSpec directions;
      directions.cap_half_angle_deg = c.half_angle_deg;
      directions.cap_axis = c.axis;
      const auto samples = generate_samples(Truth{}, c.samples, c.sigma,
                                            7000 + static_cast<std::uint64_t>(seed), directions);
      const FitOutcome outcome = fit_calibration(samples, FitOptions{});
      ASSERT_TRUE(outcome.ok()) << c.half_angle_deg << " deg, seed " << seed;
      const FitResult& r = *outcome.result;
      if (r.model != Model::full) ++reduced;
      for (int i = 0; i < 3; ++i) {
        abs_z.push_back(std::abs(r.b(i) - Truth{}.b(i)) / r.b_stddev(i));
      }
    }
    const double m = median(abs_z);
    std::printf(
        "[model choice] cap %2.0f deg sigma %.0f N %6zu: median |z| of b %.2f, reduced %d/%d\n",
        c.half_angle_deg, c.sigma, c.samples, m, reduced, c.seeds);
    EXPECT_GE(m, kMedianAbsZMin) << c.half_angle_deg << " deg, sigma " << c.sigma << ", N "
                                 << c.samples;
    EXPECT_LE(m, kMedianAbsZMax) << c.half_angle_deg << " deg, sigma " << c.sigma << ", N "
                                 << c.samples;
  }
}

// A reported stddev is never smaller than the difference to the richer model it stands in for.
TEST(ModelChoice, AReducedModelsStddevCoversItsDifferenceToTheFullModel) {
  int reduced = 0;
  for (int seed = 0; seed < 40; ++seed) {
    DirectionSpec directions;
    directions.cap_half_angle_deg = 45;
    directions.cap_axis = {1, 1, 0.3};
    // A sphere truth: the simpler models are right, so auto takes them often.
    Truth sphere;
    sphere.K = Eigen::Matrix3d::Identity() / 230.0;
    const auto samples =
        generate_samples(sphere, 3000, 2.0, 9100 + static_cast<std::uint64_t>(seed), directions);
    const FitOutcome automatic = fit_calibration(samples, FitOptions{});
    FitOptions full_options;
    full_options.model = Model::full;
    const FitOutcome full = fit_calibration(samples, full_options);
    ASSERT_TRUE(automatic.ok() && full.ok());
    if (automatic.result->model == Model::full) continue;
    ++reduced;
    for (int i = 0; i < 3; ++i) {
      EXPECT_GE(automatic.result->b_stddev(i),
                std::abs(automatic.result->b(i) - full.result->b(i)) * (1 - 1e-12))
          << "seed " << seed << " axis " << i;
    }
  }
  // Otherwise the check above checked nothing.
  EXPECT_GT(reduced, 10);
}

// The case that started it: on a 30 deg cap the sphere fits as well as the ellipsoid but its
// centre is tens of counts off; auto must not pick it.
TEST(ModelChoice, AutoDoesNotTakeABiasedSphereOnAThirtyDegreeCap) {
  DirectionSpec directions;
  directions.cap_half_angle_deg = 30;
  directions.cap_axis = {1, 1, 0.3};
  const auto samples = generate_samples(Truth{}, 10000, 1.0, 4242, directions);
  FitOptions offset_options;
  offset_options.model = Model::offset;
  const FitOutcome offset = fit_calibration(samples, offset_options);
  ASSERT_TRUE(offset.ok());
  // Precondition: the sphere's centre is far off while it claims a small stddev.
  const double offset_error = (offset.result->b - Truth{}.b).norm();
  ASSERT_GT(offset_error, 10 * offset.result->b_stddev.norm());
  const FitOutcome automatic = fit_calibration(samples, FitOptions{});
  ASSERT_TRUE(automatic.ok());
  EXPECT_NE(automatic.result->model, Model::offset);
  const Eigen::Vector3d error = automatic.result->b - Truth{}.b;
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(error(i)), 4 * automatic.result->b_stddev(i)) << "axis " << i;
  }
}

}  // namespace
}  // namespace magcal::fit
