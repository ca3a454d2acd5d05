// The fit over samples read again for each pass (SamplePasses without in_memory()): the same
// result to the bit as over the same samples in memory, with no per-sample state kept.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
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
  // Few samples in memory: the rounds select among all residuals, without the histogram that
  // samples read again are selected by.
  auto few = generate_samples(truth, 3000, 3.0, 8);
  magcal::fit::testing::add_outliers(few, 0.02, 300.0, 8);
  out.push_back({"3000 samples, 2 % outliers", few});
  // A sensor left still for a while: 40000 equal samples, whose equal residuals fill one bucket
  // of the median's histogram past what is collected, down to the last bit.
  auto still = generate_samples(truth, 6000, 1.0, 5);
  still.insert(still.begin() + 3000, 40000, still[2999]);
  out.push_back({"40000 equal samples", still});
  // Every 10th sample far off (40960 samples: the evenly spaced subsample that brackets the
  // k-th residual in memory takes exactly those), so the bracket misses and the k-th is
  // selected over all residuals.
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

}  // namespace
