// The fit's loops over samples in memory, in every instruction-set version this processor runs:
// each gives, bit for bit, what the same step gives one sample at a time (as the passes over
// samples read again take them), so which version a machine picks never changes a fit.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Cholesky>
#include <Eigen/QR>

#include "kernels.hpp"

namespace {

using magcal::fit::detail::kernel_versions;
using magcal::fit::detail::MomentSums;
using magcal::fit::detail::ResidualOf;
using magcal::fit::detail::ScatterSum;

// words[w] bit j: sample 64 w + j within the limit, one sample at a time.
std::vector<std::uint64_t> one_at_a_time(const ResidualOf& residual,
                                         const std::vector<Eigen::Vector3d>& m, double limit) {
  std::vector<std::uint64_t> words((m.size() + 63) / 64, 0);
  for (std::size_t i = 0; i < m.size(); ++i) {
    if (residual(m[i]) <= limit) words[i / 64] |= std::uint64_t{1} << (i % 64);
  }
  return words;
}

// A soft-iron ellipsoid: axes 0.5..2 in a random rotation, centre b.
struct Ellipsoid {
  Eigen::Matrix3d A;
  Eigen::Vector3d b;
};

Ellipsoid random_ellipsoid(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> axis(0.5, 2.0);
  std::normal_distribution<double> normal(0, 1);
  Eigen::Matrix3d q = Eigen::Matrix3d::NullaryExpr([&] { return normal(rng); });
  q = q.householderQr().householderQ();
  const Eigen::Vector3d inverse_squares(1 / std::pow(axis(rng), 2), 1 / std::pow(axis(rng), 2),
                                        1 / std::pow(axis(rng), 2));
  return {q * inverse_squares.asDiagonal() * q.transpose(),
          Eigen::Vector3d(normal(rng), normal(rng), normal(rng)) * 3};
}

// Samples near the surface, and the ones arithmetic treats apart: the centre itself, far and
// overflowing samples (+inf residual), non-finite coordinates.
std::vector<Eigen::Vector3d> samples_around(const Ellipsoid& e, std::size_t n,
                                            std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0, 1);
  const Eigen::LLT<Eigen::Matrix3d> llt(e.A);
  const Eigen::Matrix3d to_surface = llt.matrixU().solve(Eigen::Matrix3d::Identity());
  std::vector<Eigen::Vector3d> m;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d u = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    m.push_back(e.b + to_surface * u * (1 + 0.05 * normal(rng)));
  }
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Eigen::Vector3d> odd{e.b,
                                         e.b + Eigen::Vector3d(1e-300, 0, 0),
                                         Eigen::Vector3d(1e200, -1e200, 1e200),
                                         Eigen::Vector3d(1e300, 1e300, 1e300),
                                         Eigen::Vector3d(inf, 0, 0),
                                         Eigen::Vector3d(nan, 1, 1),
                                         Eigen::Vector3d(-inf, inf, 0)};
  for (std::size_t k = 0; k < odd.size(); ++k) m[(k * 97 + 5) % n] = odd[k];
  return m;
}

TEST(Kernels, EveryResidualTestGivesTheBitsOfTheTestOneSampleAtATime) {
  std::mt19937_64 rng(20261225);
  int compared = 0;
  for (int trial = 0; trial < 50; ++trial) {
    const Ellipsoid e = random_ellipsoid(rng);
    const ResidualOf residual(e.A, e.b);
    // Counts that end mid-word and mid-vector, and one word exactly.
    const std::size_t n = 64 + static_cast<std::size_t>(trial) * 37 % 1000;
    const std::vector<Eigen::Vector3d> m = samples_around(e, n, rng);
    // The limit at a sample's own residual too: `<=` must hold there in every version.
    for (const double limit :
         {0.0, 0.01, 0.05, residual(m[n / 2]), 1e308, std::numeric_limits<double>::infinity()}) {
      const std::vector<std::uint64_t> expected = one_at_a_time(residual, m, limit);
      for (const auto& version : kernel_versions()) {
        if (!version.supported) continue;
        std::vector<std::uint64_t> words(expected.size(), 0xA5A5A5A5A5A5A5A5);
        version.kernels.within_words(residual, m.data(), m.size(), limit, words.data());
        ASSERT_EQ(words, expected) << version.isa << ", trial " << trial << ", limit " << limit;
        ++compared;
      }
    }
  }
  EXPECT_GE(compared, 50 * 6);
}

TEST(Kernels, EveryMomentRunGivesTheSumsOfTheSamplesAddedOneAtATime) {
  std::mt19937_64 rng(77);
  int compared = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Ellipsoid e = random_ellipsoid(rng);
    const std::size_t n = 1 + static_cast<std::size_t>(trial) * 53;
    std::vector<Eigen::Vector3d> m = samples_around(e, std::max<std::size_t>(n, 100), rng);
    m.resize(n);
    for (Eigen::Vector3d& v : m) {
      if (!v.allFinite() || v.cwiseAbs().maxCoeff() > 1e6) v = e.b;  // the fit's input is finite
    }
    const Eigen::Vector3d centre = e.b + Eigen::Vector3d(0.1, -0.2, 0.3);
    const double scale = std::ldexp(1.0, trial % 5 - 2);  // a power of two, as the fit's is
    // Sums that hold something already, as a group's do when its run comes in pieces.
    MomentSums before;
    before.add(Eigen::Vector3d(0.5, 0.25, -1));
    ScatterSum scatter_before;
    scatter_before.add(Eigen::Vector3d(0.5, 0.25, -1));
    MomentSums expected = before;
    ScatterSum expected_scatter = scatter_before;
    for (const Eigen::Vector3d& v : m) {
      const Eigen::Vector3d x = (v - centre) / scale;
      expected.add(x);
      expected_scatter.add(x);
    }
    for (const auto& version : kernel_versions()) {
      if (!version.supported) continue;
      SCOPED_TRACE(std::string(version.isa) + ", trial " + std::to_string(trial));
      MomentSums sums = before;
      ScatterSum scatter = scatter_before;
      version.kernels.moment_run(sums, &scatter, m.data(), m.size(), centre, scale);
      EXPECT_EQ(sums.sum, expected.sum);
      EXPECT_EQ(sums.count, expected.count);
      EXPECT_EQ(scatter.mirrored(), expected_scatter.mirrored());
      MomentSums alone = before;
      version.kernels.moment_run(alone, nullptr, m.data(), m.size(), centre, scale);
      EXPECT_EQ(alone.sum, expected.sum);
      ++compared;
    }
  }
  EXPECT_GE(compared, 20);
}

TEST(Kernels, TheBaselineIsAlwaysBuiltAndSupported) {
  const auto versions = kernel_versions();
  ASSERT_FALSE(versions.empty());
  EXPECT_EQ(std::string(versions.front().isa), "baseline");
  EXPECT_TRUE(versions.front().supported);
}

}  // namespace
