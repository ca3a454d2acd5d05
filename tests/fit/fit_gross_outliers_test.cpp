// A few gross samples (a 1e10 line, a plausible-looking line far off the sphere) leave the fit
// as it is without them: the robust start sets them aside before the first fit.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "bazhin_capture.hpp"
#include "fit_test_support.hpp"
#include "magcal/fit/fit.hpp"

namespace magcal::fit {
namespace {

using testing::generate_samples;
using testing::Truth;

// With the gross samples left out the fit sees the same inliers, so b and K may move only by
// what another split into jackknife groups and another sum order bring: a hundredth of b's own
// stddev, 1e-6 of K. The old start moved the capture's b_x by 1330 counts, 300 stddevs.
constexpr double kShareOfBStddev = 0.01;
constexpr double kRelativeK = 1e-6;

// `gross` inserted into `clean` at positions drawn from `seed`; returns the positions.
std::vector<std::size_t> insert_gross(std::vector<Eigen::Vector3d>& samples,
                                      const std::vector<Eigen::Vector3d>& gross,
                                      std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<std::size_t> at;
  for (const Eigen::Vector3d& m : gross) {
    std::uniform_int_distribution<std::size_t> where(0, samples.size());
    const std::size_t i = where(rng);
    samples.insert(samples.begin() + static_cast<std::ptrdiff_t>(i), m);
    for (std::size_t& j : at) j += j >= i ? 1 : 0;
    at.push_back(i);
  }
  return at;
}

void expect_as_clean(const FitResult& clean, const FitOutcome& outcome,
                     const std::vector<std::size_t>& gross_at) {
  ASSERT_TRUE(outcome.ok()) << outcome.refusal->message;
  const FitResult& r = *outcome.result;
  EXPECT_EQ(r.verdict, Verdict::good);
  EXPECT_EQ(r.model, clean.model);
  for (int i = 0; i < 3; ++i) {
    EXPECT_LE(std::abs(r.b(i) - clean.b(i)), kShareOfBStddev * clean.b_stddev(i))
        << "b " << r.b.transpose() << " clean " << clean.b.transpose();
  }
  EXPECT_LE((r.K - clean.K).norm(), kRelativeK * clean.K.norm()) << r.K << "\nclean\n" << clean.K;
  EXPECT_EQ(r.outliers, clean.outliers + gross_at.size());
  ASSERT_EQ(r.inlier.size(), r.samples_total);
  for (std::size_t i : gross_at) EXPECT_FALSE(r.inlier[i]) << "gross sample " << i;
}

std::vector<std::vector<Eigen::Vector3d>> gross_sets() {
  return {
      {{1e10, 1e10, 1e10}},
      {{3000, 64, 1}},
      {{3000, 64, 1}, {-2500, 900, 40}, {1e10, 1e10, 1e10}, {-60, -4000, 7}, {2, 5, 3500}},
  };
}

TEST(GrossOutliers, OneGrossLineLeavesTheBazhinCaptureFitAsItWas) {
  const auto [capture, options, clean] = testing::bazhin_capture_fit();
  ASSERT_EQ(capture.size(), testing::kBazhinSamples);
  ASSERT_TRUE(clean.ok());
  for (const auto& gross : gross_sets()) {
    for (std::uint64_t seed = 1; seed <= 5; ++seed) {
      SCOPED_TRACE(std::to_string(gross.size()) + " gross, seed " + std::to_string(seed));
      auto samples = capture;
      const auto at = insert_gross(samples, gross, seed);
      expect_as_clean(*clean.result, fit_calibration(samples, options), at);
    }
  }
  // Appended, as the line `1e10 1e10 1e10` at the end of the file.
  auto appended = capture;
  appended.emplace_back(1e10, 1e10, 1e10);
  expect_as_clean(*clean.result, fit_calibration(appended, options), {testing::kBazhinSamples});
}

TEST(GrossOutliers, OneToThreeGrossSamplesLeaveASphereFitAsItWas) {
  const Truth truth;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto clean_samples = generate_samples(truth, 2000, 2.0, 40 + seed);
    const FitOutcome clean = fit_calibration(clean_samples, FitOptions{});
    ASSERT_TRUE(clean.ok());
    // Ten field radii off in a random direction, or 1e10, or both.
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> normal(0.0, 1.0);
    std::vector<Eigen::Vector3d> gross;
    for (std::uint64_t k = 0; k < 1 + seed % 3; ++k) {
      const Eigen::Vector3d direction = testing::draw_vector(normal, rng).normalized();
      gross.push_back(k == 1 ? Eigen::Vector3d::Constant(-1e10)
                             : Eigen::Vector3d(truth.b + 3000.0 * direction));
    }
    SCOPED_TRACE("seed " + std::to_string(seed) + ", " + std::to_string(gross.size()) + " gross");
    auto samples = clean_samples;
    const auto at = insert_gross(samples, gross, seed);
    expect_as_clean(*clean.result, fit_calibration(samples, FitOptions{}), at);
  }
}

// The samples that are left really are flat: set aside or not, the gross one does not make
// them a fit.
TEST(GrossOutliers, ALineOrAPlaneWithAGrossSampleIsStillRefused) {
  const Truth truth;
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 200; ++i) line.emplace_back(i, 2.0 * i, -0.5 * i);
  line.emplace_back(1e10, -1e10, 1e10);
  const FitOutcome on_line = fit_calibration(line, FitOptions{});
  ASSERT_FALSE(on_line.ok());
  EXPECT_EQ(on_line.refusal->code, RefusalCode::degenerate_geometry);
  EXPECT_NE(on_line.refusal->message.find("lie on a line"), std::string::npos)
      << on_line.refusal->message;
  EXPECT_NE(on_line.refusal->message.find("but 1 far from the rest"), std::string::npos)
      << on_line.refusal->message;

  auto plane = generate_samples(truth, 500, 1.0, 4);
  for (auto& m : plane) m.z() = 5;
  for (const Eigen::Vector3d& gross :
       {Eigen::Vector3d(3000, 64, 1e4), Eigen::Vector3d(0, 0, 1e10)}) {
    auto samples = plane;
    samples.insert(samples.begin() + 100, gross);
    const FitOutcome in_plane = fit_calibration(samples, FitOptions{});
    ASSERT_FALSE(in_plane.ok());
    EXPECT_EQ(in_plane.refusal->code, RefusalCode::degenerate_geometry);
    EXPECT_NE(in_plane.refusal->message.find("lie in a plane"), std::string::npos)
        << in_plane.refusal->message;
  }
}

// Without outlier rejection every sample is fitted, the gross one too: the start sets none
// aside, and the check sees what the fit would. The refusal says the far sample is why, not
// that the capture lies on a line, which 347 of its 348 samples do not.
TEST(GrossOutliers, WithoutOutlierRejectionAGrossSampleIsNamedAsWhatMakesTheRestLookFlat) {
  auto samples = testing::bazhin_capture();
  samples.emplace_back(1e10, 1e10, 1e10);
  FitOptions options;
  options.reject_outliers = false;
  const FitOutcome outcome = fit_calibration(samples, options);
  ASSERT_FALSE(outcome.ok());
  EXPECT_EQ(outcome.refusal->code, RefusalCode::outliers_dominate);
  const std::string said = "one sample far from the rest (sample " +
                           std::to_string(samples.size()) +
                           ", 1e+10 1e+10 1e+10) dominates their spread";
  EXPECT_NE(outcome.refusal->message.find(said), std::string::npos) << outcome.refusal->message;
  EXPECT_NE(outcome.refusal->message.find("the other " + std::to_string(samples.size() - 1) +
                                          " do not; outlier rejection would drop it: drop "
                                          "--no-outlier-rejection or remove it"),
            std::string::npos)
      << outcome.refusal->message;
  EXPECT_EQ(outcome.refusal->message.find("all samples lie on a line"), std::string::npos)
      << outcome.refusal->message;

  // Three far samples in the middle: counted, the first named.
  auto three = testing::bazhin_capture();
  for (int k = 0; k < 3; ++k)
    three.insert(three.begin() + 100 + k, Eigen::Vector3d(1e10, -1e10 * k, 1e10));
  const FitOutcome dominated = fit_calibration(three, options);
  ASSERT_FALSE(dominated.ok());
  EXPECT_EQ(dominated.refusal->code, RefusalCode::outliers_dominate);
  EXPECT_NE(dominated.refusal->message.find(
                "3 samples far from the rest (the first is sample 101, 1e+10 -0 1e+10)"),
            std::string::npos)
      << dominated.refusal->message;

  // Samples on a line are on a line with or without a far one: still DEGENERATE_GEOMETRY.
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 200; ++i) line.emplace_back(i, 2.0 * i, -0.5 * i);
  line.emplace_back(1e10, -1e10, 1e10);
  const FitOutcome on_line = fit_calibration(line, options);
  ASSERT_FALSE(on_line.ok());
  EXPECT_EQ(on_line.refusal->code, RefusalCode::degenerate_geometry);
  EXPECT_NE(on_line.refusal->message.find("all samples lie on a line"), std::string::npos)
      << on_line.refusal->message;
}

// A far sample beyond the magnitudes the fit takes (1e30) beside a capture: without outlier
// rejection the refusal names it and says rejection would drop it, not that all samples want
// smaller units, which 347 of 348 do not; with rejection it is set aside. The samples all that
// large are refused as before, as out of range (fit_refusal_test).
TEST(GrossOutliers, WithoutOutlierRejectionASampleTooLargeToFitIsNamed) {
  FitOptions options;
  options.reject_outliers = false;
  for (const double huge : {1e32, 1e300}) {
    SCOPED_TRACE(huge);
    auto samples = testing::bazhin_capture();
    samples.emplace_back(huge, huge, -huge);
    EXPECT_TRUE(fit_calibration(samples, FitOptions{}).ok());
    const FitOutcome outcome = fit_calibration(samples, options);
    ASSERT_FALSE(outcome.ok());
    EXPECT_EQ(outcome.refusal->code, RefusalCode::outliers_dominate) << outcome.refusal->message;
    char value[64];
    std::snprintf(value, sizeof value, "%.3g %.3g %.3g", huge, huge, -huge);
    EXPECT_NE(outcome.refusal->message.find("one sample far from the rest (sample " +
                                            std::to_string(samples.size()) + ", " + value +
                                            ") is too large to fit"),
              std::string::npos)
        << outcome.refusal->message;
    EXPECT_NE(outcome.refusal->message.find("outlier rejection would drop it"), std::string::npos)
        << outcome.refusal->message;
    EXPECT_EQ(outcome.refusal->message.find("smaller units"), std::string::npos)
        << outcome.refusal->message;
  }

  // Two, the first named and both counted.
  auto two = testing::bazhin_capture();
  two.insert(two.begin() + 10, Eigen::Vector3d(1e32, 1, 1));
  two.insert(two.begin() + 20, Eigen::Vector3d(1, 1e35, 1));
  const FitOutcome both = fit_calibration(two, options);
  ASSERT_FALSE(both.ok());
  EXPECT_EQ(both.refusal->code, RefusalCode::outliers_dominate);
  EXPECT_NE(both.refusal->message.find(
                "2 samples far from the rest (the first is sample 11, 1e+32 1 1) are too large"),
            std::string::npos)
      << both.refusal->message;
  EXPECT_NE(both.refusal->message.find("would drop them"), std::string::npos)
      << both.refusal->message;
}

}  // namespace
}  // namespace magcal::fit
