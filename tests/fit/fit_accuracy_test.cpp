// Accuracy targets at N = 1e5 against the plain algebraic baseline, and the honesty of the
// reported standard deviations over many noisy data sets.
#include <algorithm>
#include <cstdio>
#include <random>

#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::DirectionSpec;
using testing::generate_samples;
using testing::relative_q_error;
using testing::Truth;

constexpr std::size_t kTargetSamples = 100000;
// Median over this many seeds; odd so the median is one of them. Single-seed errors scatter by
// ~50 %, so 21 seeds pin the median to ~10 %.
constexpr int kTargetSeeds = 21;

// The accuracy targets fit/README.md "Tolerances and measured figures" states (db in counts,
// dQ relative Frobenius error of K^T K).
constexpr double kSphereShapeTarget = 3.5e-4;  // full sphere, sigma = 3
constexpr double kSphereOffsetTarget = 0.03;   // full sphere, sigma = 3
constexpr double kCapOffsetTarget = 0.4;       // 60 deg cap, sigma = 1

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

struct Scenario {
  const char* name;
  Truth truth;
  double sigma;
  DirectionSpec directions;
  double outlier_share = 0;
  int gross = 0;  // gross samples inserted: a 1e10 line, the rest 10 field radii off
};

struct Errors {
  double ours_dq = 0, ours_db = 0, baseline_dq = 0, baseline_db = 0;
};

Errors measure(const Scenario& s) {
  std::vector<double> dq, db, base_dq, base_db;
  const double radius = std::pow(std::abs(s.truth.K.determinant()), -1.0 / 3.0);
  for (int seed = 0; seed < kTargetSeeds; ++seed) {
    auto samples = generate_samples(s.truth, kTargetSamples, s.sigma,
                                    1000 + static_cast<std::uint64_t>(seed), s.directions);
    if (s.outlier_share > 0) {
      testing::add_outliers(samples, s.outlier_share, radius, static_cast<std::uint64_t>(seed));
    }
    std::mt19937_64 rng(static_cast<std::uint64_t>(seed) + 77);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (int k = 0; k < s.gross; ++k) {
      const Eigen::Vector3d gross =
          k == 0 ? Eigen::Vector3d::Constant(1e10)
                 : Eigen::Vector3d(s.truth.b +
                                   10 * radius * testing::draw_vector(normal, rng).normalized());
      const auto at = static_cast<std::ptrdiff_t>(samples.size() * static_cast<std::size_t>(k + 1) /
                                                  static_cast<std::size_t>(s.gross + 1));
      samples.insert(samples.begin() + at, gross);
    }
    FitOptions options;
    options.model = Model::full;
    const auto outcome = fit_calibration(samples, options);
    EXPECT_TRUE(outcome.ok()) << s.name;
    if (!outcome.ok()) continue;
    dq.push_back(relative_q_error(outcome.result->K, s.truth.K));
    db.push_back((outcome.result->b - s.truth.b).norm());
    Eigen::Matrix3d K;
    Eigen::Vector3d b;
    if (testing::baseline_algebraic_fit(samples, K, b)) {
      base_dq.push_back(relative_q_error(K, s.truth.K));
      base_db.push_back((b - s.truth.b).norm());
    } else {
      base_dq.push_back(1e9);  // the baseline gave no ellipsoid at all
      base_db.push_back(1e9);
    }
  }
  Errors e;
  if (dq.empty()) return e;
  e = {median(dq), median(db), median(base_dq), median(base_db)};
  std::printf("[accuracy] %-40s ours dQ %.2e db %.3f | baseline dQ %.2e db %.3f%s\n", s.name,
              e.ours_dq, e.ours_db, e.baseline_dq, e.baseline_db,
              e.baseline_dq >= 1e9 ? " (baseline: no ellipsoid in most seeds)" : "");
  return e;
}

Truth strong_soft_iron_far_offset() {
  // Axes 175..310 counts (a 1.8:1 squash with rotation) and an offset ~5 field radii away.
  Truth t;
  t.K << 1 / 300.0, 0.0008, -0.0005,  //
      0.0008, 1 / 180.0, 0.0004,      //
      -0.0005, 0.0004, 1 / 240.0;
  t.b << 700, -900, 400;
  return t;
}

TEST(Accuracy, FullSphere) {
  const Errors e = measure({"full sphere, sigma 3", Truth{}, 3.0, {}});
  EXPECT_LE(e.ours_dq, kSphereShapeTarget);
  EXPECT_LE(e.ours_db, kSphereOffsetTarget);
  // The uncorrected fit's K^T K error does not shrink with N: noise inflates the quadric.
  EXPECT_GT(e.baseline_dq, 1.8 * e.ours_dq);
}

TEST(Accuracy, SixtyDegreeCap) {
  const Errors e = measure({"60 deg cap about z, sigma 1", Truth{}, 1.0, {60, {0, 0, 1}}});
  EXPECT_LE(e.ours_db, kCapOffsetTarget);
  EXPECT_GT(e.baseline_db, 10 * e.ours_db);  // baseline: several counts
}

TEST(Accuracy, TiltedCaps) {
  const Errors tilted =
      measure({"60 deg cap about (1,1,0.3), sigma 1", Truth{}, 1.0, {60, {1, 1, 0.3}}});
  EXPECT_LE(tilted.ours_db, kCapOffsetTarget);
  EXPECT_GT(tilted.baseline_db, 5 * tilted.ours_db);
  const Errors wide =
      measure({"75 deg cap about (-1,0.5,-2), sigma 1", Truth{}, 1.0, {75, {-1, 0.5, -2}}});
  EXPECT_LE(wide.ours_db, kCapOffsetTarget);
  EXPECT_GT(wide.baseline_db, 5 * wide.ours_db);
}

TEST(Accuracy, StrongSoftIronAndFarOffset) {
  const Errors e =
      measure({"strong soft iron, offset 5R, sigma 3", strong_soft_iron_far_offset(), 3.0, {}});
  EXPECT_LE(e.ours_dq, kSphereShapeTarget);
  // The short axis (175 counts) sees the same 3 counts of noise as a larger relative error; the
  // offset target is scaled by the truth's mean radius against the thesis's (~233 counts).
  EXPECT_LE(e.ours_db, kSphereOffsetTarget * 1.1);
  EXPECT_GT(e.baseline_dq, 1.8 * e.ours_dq);
  const Errors cap = measure({"strong soft iron, 60 deg cap, sigma 1",
                              strong_soft_iron_far_offset(),
                              1.0,
                              {60, {0, 1, 1}}});
  EXPECT_LE(cap.ours_db, kCapOffsetTarget);
}

TEST(Accuracy, TwoPercentOutliers) {
  const Errors sphere = measure({"full sphere, sigma 3, 2 % outliers", Truth{}, 3.0, {}, 0.02});
  EXPECT_LE(sphere.ours_dq, kSphereShapeTarget);
  EXPECT_LE(sphere.ours_db, kSphereOffsetTarget);
  EXPECT_GT(sphere.baseline_db, 10 * sphere.ours_db);
  const Errors cap =
      measure({"60 deg cap, sigma 1, 2 % outliers", Truth{}, 1.0, {60, {0, 0, 1}}, 0.02});
  EXPECT_LE(cap.ours_db, kCapOffsetTarget);
}

// A few gross samples (a 1e10 line, lines 10 field radii off) are set aside by the robust
// start: the targets of clean data hold.
TEST(Accuracy, ThreeGrossSamples) {
  const Errors sphere = measure({"full sphere, sigma 3, 3 gross samples", Truth{}, 3.0, {}, 0, 3});
  EXPECT_LE(sphere.ours_dq, kSphereShapeTarget);
  EXPECT_LE(sphere.ours_db, kSphereOffsetTarget);
  const Errors cap =
      measure({"60 deg cap, sigma 1, 3 gross samples", Truth{}, 1.0, {60, {0, 0, 1}}, 0, 3});
  EXPECT_LE(cap.ours_db, kCapOffsetTarget);
}

// Honesty: over many data sets, z = (estimate - truth) / reported stddev should look standard
// normal. A jackknife with 32 groups has 31 degrees of freedom (t: std ~1.03); the band
// [0.75, 1.35] fails a stddev that is off by a third either way, and 150+ seeds estimate a
// std to ~6 %.
constexpr double kZStdLow = 0.75;
constexpr double kZStdHigh = 1.35;
constexpr double kZMeanLimit = 0.3;  // bias below a third of the reported stddev

void check_honesty(const char* name, Form form, std::size_t count, double sigma,
                   const DirectionSpec& directions, int seeds, double outlier_share = 0) {
  const Truth truth;
  const Eigen::Matrix3d K_true = form == Form::upper ? truth.K : testing::symmetric_form(truth.K);
  Eigen::Array<double, 12, 1> sum = Eigen::Array<double, 12, 1>::Zero();
  Eigen::Array<double, 12, 1> sum_sq = Eigen::Array<double, 12, 1>::Zero();
  int fitted = 0;
  for (int seed = 0; seed < seeds; ++seed) {
    auto samples =
        generate_samples(truth, count, sigma, 5000 + static_cast<std::uint64_t>(seed), directions);
    if (outlier_share > 0) {
      testing::add_outliers(samples, outlier_share, 233.0, static_cast<std::uint64_t>(seed));
    }
    FitOptions options;
    options.model = Model::full;
    options.form = form;
    const auto outcome = fit_calibration(samples, options);
    ASSERT_TRUE(outcome.ok());
    const FitResult& r = *outcome.result;
    Eigen::Array<double, 12, 1> z = Eigen::Array<double, 12, 1>::Zero();
    for (int i = 0; i < 3; ++i) z(i) = (r.b(i) - truth.b(i)) / r.b_stddev(i);
    for (int i = 0; i < 9; ++i) {
      const int row = i / 3;
      const int col = i % 3;
      if (form == Form::upper && row > col) continue;  // structural zeros
      z(3 + i) = (r.K(row, col) - K_true(row, col)) / r.K_stddev(row, col);
    }
    sum += z;
    sum_sq += z * z;
    ++fitted;
  }
  const Eigen::Array<double, 12, 1> mean = sum / fitted;
  const Eigen::Array<double, 12, 1> std_dev = (sum_sq / fitted - mean * mean).sqrt();
  std::printf("[honesty] %-32s z std b: %.2f %.2f %.2f  K:", name, std_dev(0), std_dev(1),
              std_dev(2));
  for (int i = 3; i < 12; ++i) std::printf(" %.2f", std_dev(i));
  std::printf("\n");
  for (int i = 0; i < 12; ++i) {
    if (form == Form::upper && i >= 3 && (i - 3) / 3 > (i - 3) % 3) continue;
    EXPECT_GE(std_dev(i), kZStdLow) << name << " component " << i;
    EXPECT_LE(std_dev(i), kZStdHigh) << name << " component " << i;
    EXPECT_LE(std::abs(mean(i)), kZMeanLimit) << name << " component " << i;
  }
}

TEST(Honesty, FullSphereSymmetric) {
  check_honesty("full sphere, symmetric", Form::symmetric, 2000, 3.0, {}, 200);
}

TEST(Honesty, FullSphereUpper) {
  check_honesty("full sphere, upper", Form::upper, 2000, 3.0, {}, 200);
}

TEST(Honesty, SixtyDegreeCap) {
  check_honesty("60 deg cap, symmetric", Form::symmetric, 5000, 1.0, {60, {0, 0, 1}}, 150);
}

TEST(Honesty, WithOutliers) {
  check_honesty("full sphere, 3 % outliers", Form::symmetric, 3000, 3.0, {}, 150, 0.03);
}

}  // namespace
}  // namespace magcal::fit
