// The fit over samples read again for each pass (SamplePasses without in_memory()): the same
// result to the bit as over the same samples in memory, with no per-sample state kept.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <numeric>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/sample_passes.hpp"

namespace {

using magcal::fit::FitOptions;
using magcal::fit::FitResult;
using magcal::fit::Model;
using magcal::fit::SamplePasses;
using magcal::fit::testing::DirectionSpec;
using magcal::fit::testing::generate_samples;
using magcal::fit::testing::Truth;

// Samples handed out as a file reader would: in runs of uneven length (1, 2, 3, ... up to
// 4099, then again), never as one block, and never as a vector the fit could keep using.
// Counts its passes.
class Rereadable final : public SamplePasses {
 public:
  explicit Rereadable(const std::vector<Eigen::Vector3d>& samples) : samples_(samples) {}
  std::size_t size() const override { return samples_.size(); }
  void pass(Visitor& visitor) const override {
    ++passes_;
    std::size_t at = 0;
    std::size_t run = 1;
    while (at < samples_.size()) {
      const std::size_t n = std::min(run, samples_.size() - at);
      copy_.assign(samples_.begin() + static_cast<std::ptrdiff_t>(at),
                   samples_.begin() + static_cast<std::ptrdiff_t>(at + n));
      visitor.chunk(copy_);
      at += n;
      run = run % 4099 + 1;
    }
  }
  int passes() const { return passes_; }

 private:
  const std::vector<Eigen::Vector3d>& samples_;
  mutable std::vector<Eigen::Vector3d> copy_;  // what a reader's chunk buffer holds
  mutable int passes_ = 0;
};

void expect_same_bits(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (Eigen::Index i = 0; i < a.size(); ++i) {
    // Bit patterns, not values: -0 and 0 differ, and a NaN would not equal itself.
    EXPECT_EQ(std::bit_cast<std::uint64_t>(a.data()[i]), std::bit_cast<std::uint64_t>(b.data()[i]))
        << what << "[" << i << "]: " << a.data()[i] << " vs " << b.data()[i];
  }
}

void expect_same_number(double a, double b, const char* what) {
  EXPECT_EQ(std::bit_cast<std::uint64_t>(a), std::bit_cast<std::uint64_t>(b))
      << what << ": " << a << " vs " << b;
}

// Every figure of the result, and the refusal when there is one.
void expect_same_outcome(const magcal::fit::FitOutcome& held,
                         const magcal::fit::FitOutcome& reread) {
  ASSERT_EQ(held.ok(), reread.ok());
  if (!held.ok()) {
    EXPECT_EQ(held.refusal->code, reread.refusal->code);
    EXPECT_EQ(held.refusal->message, reread.refusal->message);
    return;
  }
  const FitResult& a = *held.result;
  const FitResult& b = *reread.result;
  EXPECT_EQ(a.model, b.model);
  expect_same_bits(a.K, b.K, "K");
  expect_same_bits(a.b, b.b, "b");
  expect_same_bits(a.K_stddev, b.K_stddev, "K_stddev");
  expect_same_bits(a.b_stddev, b.b_stddev, "b_stddev");
  expect_same_number(a.field_radius, b.field_radius, "field_radius");
  expect_same_number(a.field_radius_stddev, b.field_radius_stddev, "field_radius_stddev");
  expect_same_bits(a.verification.center, b.verification.center, "verification.center");
  expect_same_number(a.verification.radius, b.verification.radius, "verification.radius");
  expect_same_number(a.verification.radius_std, b.verification.radius_std, "radius_std");
  expect_same_bits(a.uncalibrated.center, b.uncalibrated.center, "uncalibrated.center");
  expect_same_number(a.uncalibrated.radius_std, b.uncalibrated.radius_std, "raw radius_std");
  expect_same_number(a.noise_sigma, b.noise_sigma, "noise_sigma");
  expect_same_number(a.relative_stddev, b.relative_stddev, "relative_stddev");
  EXPECT_EQ(a.coverage.hit, b.coverage.hit);
  EXPECT_EQ(a.jackknife_groups, b.jackknife_groups);
  EXPECT_EQ(a.samples_total, b.samples_total);
  EXPECT_EQ(a.samples_used, b.samples_used);
  EXPECT_EQ(a.outliers, b.outliers);
  EXPECT_EQ(a.verdict, b.verdict);
  ASSERT_EQ(a.issues.size(), b.issues.size());
  for (std::size_t i = 0; i < a.issues.size(); ++i) {
    EXPECT_EQ(a.issues[i].code, b.issues[i].code);
    EXPECT_EQ(a.issues[i].message, b.issues[i].message);
  }
  // In memory the inliers are a mask; read again they are not kept.
  EXPECT_EQ(a.inlier.size(), a.samples_total);
  EXPECT_EQ(static_cast<std::size_t>(std::count(a.inlier.begin(), a.inlier.end(), true)),
            a.samples_used);
  EXPECT_TRUE(b.inlier.empty());
}

struct Case {
  std::string name;
  std::vector<Eigen::Vector3d> samples;
};

std::vector<Case> cases() {
  std::vector<Case> out;
  const Truth truth;
  out.push_back({"sphere sigma 2", generate_samples(truth, 20000, 2.0, 11)});
  for (double cap : {30.0, 45.0, 60.0}) {
    DirectionSpec d;
    d.cap_half_angle_deg = cap;
    d.cap_axis = Eigen::Vector3d(1, 2, 3);
    out.push_back({"cap " + std::to_string(static_cast<int>(cap)),
                   generate_samples(truth, 8000, 1.5, 100 + static_cast<std::uint64_t>(cap), d)});
  }
  auto spiky = generate_samples(truth, 30000, 3.0, 7);
  magcal::fit::testing::add_outliers(spiky, 0.02, 300.0, 7);
  out.push_back({"2 % outliers", spiky});
  out.push_back({"30 samples", generate_samples(truth, 30, 1.0, 3)});
  // Few samples: the probe is every sample, in memory and read again.
  auto few = generate_samples(truth, 3000, 3.0, 8);
  magcal::fit::testing::add_outliers(few, 0.02, 300.0, 8);
  out.push_back({"3000 samples, 2 % outliers", few});
  // A sensor left still for a while: 40000 equal samples, so the probe (above 32768 samples a
  // subsample) is mostly one point and its median a residual many samples share.
  auto still = generate_samples(truth, 6000, 1.0, 5);
  still.insert(still.begin() + 3000, 40000, still[2999]);
  out.push_back({"40000 equal samples", still});
  // Every 10th sample far off (40960 samples: an evenly spaced subsample of 4096 would take
  // exactly those; the probe's jitter does not).
  auto striped = generate_samples(truth, 40960, 2.0, 15);
  for (std::size_t i = 0; i < striped.size(); i += 10) striped[i] *= 1.5;
  out.push_back({"every 10th sample off", striped});
  // Integer counts, as a 12-bit sensor gives them: many equal residuals.
  auto counts = generate_samples(truth, 20000, 2.0, 9);
  for (auto& m : counts) m = m.array().round().matrix();
  out.push_back({"integer counts", counts});
  // Gross samples the robust start sets aside: a 1e10 line, lines far off the ellipsoid.
  auto gross = generate_samples(truth, 5000, 2.0, 13);
  gross.insert(gross.begin() + 1234, Eigen::Vector3d(1e10, 1e10, 1e10));
  gross.insert(gross.begin() + 17, Eigen::Vector3d(3000, 64, 1));
  gross.emplace_back(-4000, 64, 1);
  out.push_back({"gross lines", gross});
  // Refusals: a plane, a NaN.
  auto flat = generate_samples(truth, 500, 1.0, 4);
  for (auto& m : flat) m.z() = 5;
  out.push_back({"plane", flat});
  auto nan = generate_samples(truth, 500, 1.0, 4);
  nan[321].y() = std::nan("");
  out.push_back({"NaN", nan});
  return out;
}

std::vector<FitOptions> option_sets() {
  std::vector<FitOptions> out;
  for (Model model : {Model::automatic, Model::full, Model::diagonal, Model::offset}) {
    FitOptions o;
    o.model = model;
    out.push_back(o);
  }
  FitOptions plain;
  plain.reject_outliers = false;
  out.push_back(plain);
  FitOptions upper;
  upper.form = magcal::fit::Form::upper;
  upper.field = 48.0;
  out.push_back(upper);
  return out;
}

TEST(FitPasses, SamplesReadAgainGiveTheSameResultToTheBitAsSamplesInMemory) {
  for (const Case& c : cases()) {
    for (const FitOptions& options : option_sets()) {
      SCOPED_TRACE(c.name + ", model " + magcal::fit::to_string(options.model) +
                   (options.reject_outliers ? "" : ", no outlier rejection"));
      const Rereadable reread(c.samples);
      expect_same_outcome(magcal::fit::fit_calibration(c.samples, options),
                          magcal::fit::fit_calibration(reread, options));
      if (options.model == Model::automatic) {
        std::printf("[passes] %s, auto: %d\n", c.name.c_str(), reread.passes());
      }
    }
  }
}

// The outlier rounds really ran in the cases above, read again: some samples were dropped.
TEST(FitPasses, OutliersAreFoundInSamplesReadAgain) {
  const Truth truth;
  auto samples = generate_samples(truth, 30000, 3.0, 7);
  const auto planted = magcal::fit::testing::add_outliers(samples, 0.02, 300.0, 7);
  const Rereadable reread(samples);
  const auto outcome = magcal::fit::fit_calibration(reread, FitOptions{});
  ASSERT_TRUE(outcome.ok());
  EXPECT_GE(outcome.result->outliers, planted.size() * 9 / 10);
  EXPECT_LE(outcome.result->outliers, planted.size() * 2);
}

// The outlier rounds' cut above 2 x 16384 samples comes from a 16384-sample probe; at or below
// it, from every sample (fit_calibration.cpp, kProbe). The tests below hold the probe's cut to
// the exact one.
constexpr std::size_t kProbeSwitch = 2 * 16384;

// The fit's residual of m under the ellipsoid of a result (K^T K = A * target^2): the distance
// to the surface to first order, |K d| / target - 1 over the gradient's length (inliers.hpp).
double residual_under(const FitResult& r, const Eigen::Vector3d& m) {
  const Eigen::Matrix3d A = r.K.transpose() * r.K / (r.target_field * r.target_field);
  const Eigen::Vector3d d = m - r.b;
  const double g = std::sqrt(d.dot(A * d));
  return std::abs((g - 1) * g / (A * d).norm());
}

// `samples` with sample i moved by `shift` raw units along the true surface's outward normal.
void shift_along_normal(const Truth& truth, Eigen::Vector3d& m, double shift) {
  const Eigen::Vector3d normal = (truth.K.transpose() * truth.K * (m - truth.b)).normalized();
  m += shift * normal;
}

double relative_difference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).cwiseAbs().maxCoeff() / b.cwiseAbs().maxCoeff();
}

// A fault that repeats every k samples, 40 sigma off the surface, is rejected as in the same
// samples shuffled, whose fault has no period a probe could line up with. 196608 = 12 x 16384
// makes the probe's stretches exactly 12 samples long, so k = 12 and 48 (12 x the cuts' stride
// of 4 over the probe) are the periods an evenly spaced probe would meet in every sample.
TEST(FitProbeCut, APeriodicFaultIsRejectedAsInTheSameSamplesShuffled) {
  const Truth truth;
  const double sigma = 2.0;
  for (const std::size_t n : {std::size_t{196608}, std::size_t{200000}}) {
    for (const std::size_t k : {2u, 3u, 4u, 7u, 8u, 12u, 16u, 48u, 64u}) {
      SCOPED_TRACE("N " + std::to_string(n) + ", every " + std::to_string(k) + "th sample");
      auto samples = generate_samples(truth, n, sigma, 40 + k);
      for (std::size_t i = 0; i < n; i += k) shift_along_normal(truth, samples[i], 40 * sigma);
      std::vector<std::size_t> order(n);
      std::iota(order.begin(), order.end(), std::size_t{0});
      std::shuffle(order.begin(), order.end(), std::mt19937_64(k));
      std::vector<Eigen::Vector3d> shuffled(n);
      for (std::size_t j = 0; j < n; ++j) shuffled[j] = samples[order[j]];

      const auto periodic = magcal::fit::fit_calibration(samples, FitOptions{});
      const auto reference = magcal::fit::fit_calibration(shuffled, FitOptions{});
      ASSERT_TRUE(periodic.ok());
      ASSERT_TRUE(reference.ok());
      const FitResult& a = *periodic.result;
      const FitResult& b = *reference.result;
      // The same samples kept: the cut decides only for samples within ~0.1 sigma of 5 sigma
      // (the probe median's error), of which ~0.1 are expected here, and none of the fault.
      std::size_t differ = 0;
      for (std::size_t j = 0; j < n; ++j) differ += a.inlier[order[j]] != b.inlier[j] ? 1u : 0u;
      EXPECT_LE(differ, 2u);
      EXPECT_NEAR(static_cast<double>(a.samples_used), static_cast<double>(b.samples_used), 2.0);
      // Same kept samples, summed in another order: rounding, ~n x 1e-16 amplified by the
      // solve; one sample more or less moves b by ~sigma / n ~ 1e-5 raw units.
      EXPECT_LE(relative_difference(a.b, b.b), 1e-7)
          << a.b.transpose() << " vs " << b.b.transpose();
      EXPECT_LE(relative_difference(a.K, b.K), 1e-7);
      if (k >= 4) {
        // A quarter or less of the samples: the fault is what the rounds reject, all of it (a
        // third or a half of them 40 sigma off pulls the exact fit too, shuffled or not).
        std::size_t faulty_kept = 0;
        for (std::size_t i = 0; i < n; i += k) faulty_kept += a.inlier[i] ? 1u : 0u;
        EXPECT_EQ(faulty_kept, 0u);
      }
    }
  }
}

// With outliers spread between 4 and 6 sigma, many samples lie near the 5-sigma cut, so where
// the cut falls shows in what is kept. The kept and rejected samples under the fitted ellipsoid
// bracket the cut the probe made; it must lie within 6.4 % of the exact cut, 5 x 1.4826 x the
// median residual of all samples. 6.4 % is 3.5 standard errors of the median of 4096 residuals
// (1 / (2 f(m) sqrt(4096)) / m = 1.8 % for |normal|, m = 0.674), the cut read from the
// probe's every 4th sample; 10 seeds all within it fail together with probability ~0.5 %.
TEST(FitProbeCut, TheProbesCutIsWithinAFewPercentOfTheExactFiveSigmaCut) {
  const Truth truth;
  const double sigma = 2.0;
  const std::size_t n = 100000;
  double worst = 0;
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    auto samples = generate_samples(truth, n, sigma, 500 + seed);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> share(0.0, 1.0);
    for (auto& m : samples) {
      if (share(rng) >= 0.05) continue;
      const double size = (4 + 2 * share(rng)) * sigma;
      shift_along_normal(truth, m, share(rng) < 0.5 ? size : -size);
    }
    const auto outcome = magcal::fit::fit_calibration(samples, FitOptions{});
    ASSERT_TRUE(outcome.ok());
    const FitResult& r = *outcome.result;
    ASSERT_EQ(r.model, Model::full);
    std::vector<double> residuals(n);
    double kept_max = 0;
    double rejected_min = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < n; ++i) {
      residuals[i] = residual_under(r, samples[i]);
      if (r.inlier[i]) {
        kept_max = std::max(kept_max, residuals[i]);
      } else {
        rejected_min = std::min(rejected_min, residuals[i]);
      }
    }
    // The bracket is the cut seen through K reconstructed from A: rounding only.
    ASSERT_LE(kept_max, rejected_min * (1 + 1e-9));
    std::nth_element(residuals.begin(), residuals.begin() + n / 2, residuals.end());
    const double exact = 5 * 1.4826 * residuals[n / 2];
    const double cut = (kept_max + rejected_min) / 2;
    EXPECT_NEAR(cut / exact, 1.0, 0.064) << "probe " << cut << ", exact " << exact;
    // The bracket is narrow enough to tell: samples lie densely around 5 sigma.
    EXPECT_LE(rejected_min - kept_max, 0.005 * exact);
    worst = std::max(worst, std::abs(cut / exact - 1));
  }
  std::printf("[probe cut] worst relative distance from the exact cut over 10 seeds: %.4f\n",
              worst);
}

// N at the switch and one sample above it fit the same distribution with the exact cut and the
// probe's: no cliff. One sample more moves b and K by about its own share, stddev / sqrt(N);
// the probe's cut decides for at most a couple of samples here (gross outliers, few of them near
// the surface), each moving the fit by a few shares; a cut or a first round that differed from the
// exact one by more than the probe's error would show as a step of many samples' shares.
TEST(FitProbeCut, OneSampleAcrossTwiceTheProbeSizeChangesTheFitByOneSamplesShare) {
  const Truth truth;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    auto above = generate_samples(truth, kProbeSwitch + 1, 2.0, 900 + seed);
    magcal::fit::testing::add_outliers(above, 0.02, 245.0, 900 + seed);
    const std::vector<Eigen::Vector3d> at(above.begin(), above.end() - 1);
    const std::vector<Eigen::Vector3d> below(above.begin(), above.end() - 2);
    const auto exact = magcal::fit::fit_calibration(at, FitOptions{});
    const auto exact_below = magcal::fit::fit_calibration(below, FitOptions{});
    const auto probed = magcal::fit::fit_calibration(above, FitOptions{});
    ASSERT_TRUE(exact.ok());
    ASSERT_TRUE(exact_below.ok());
    ASSERT_TRUE(probed.ok());
    const FitResult& e = *exact.result;
    const FitResult& p = *probed.result;
    // The same samples kept, and the one added, but for the few outliers that landed within the
    // probe's error (~0.1 sigma) of the cut.
    std::size_t differ = 0;
    for (std::size_t i = 0; i < at.size(); ++i) differ += p.inlier[i] != e.inlier[i] ? 1u : 0u;
    EXPECT_LE(differ, 2u);
    const double share = 1 / std::sqrt(static_cast<double>(at.size()));
    // The added sample and each one the cut decided differently, at up to ~5.3 sigma, pull by
    // up to ~6 shares each; twice that for where on the ellipsoid they sit.
    const double bound = 12 * static_cast<double>(1 + differ) * share;
    for (int i = 0; i < 3; ++i) {
      EXPECT_LE(std::abs(p.b[i] - e.b[i]), bound * e.b_stddev[i]) << "b[" << i << "]";
    }
    for (Eigen::Index i = 0; i < 9; ++i) {
      EXPECT_LE(std::abs(p.K.data()[i] - e.K.data()[i]), bound * e.K_stddev.data()[i] + 1e-12)
          << "K[" << i << "]";
    }
    // The step across the switch is no larger than a step below it, give or take the sample.
    const double step = (p.b - e.b).norm();
    const double step_below = (e.b - exact_below.result->b).norm();
    std::printf("[probe switch] seed %d: |db| across %.3g, below %.3g (share x stddev %.3g)\n",
                static_cast<int>(seed), step, step_below, share * e.b_stddev.norm());
  }
}

}  // namespace
