// The outlier rounds' residual test in every instruction-set version this processor runs: each
// gives, bit for bit, the per-sample test (ResidualOf's operator() <= limit) that the passes over
// samples read again use, so which version a machine picks never changes a fit.
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <gtest/gtest.h>

#include "within_words.hpp"

namespace {

using magcal::fit::detail::ResidualOf;
using magcal::fit::detail::within_words_versions;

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

TEST(WithinWords, EveryVersionGivesTheBitsOfTheTestOneSampleAtATime) {
  std::mt19937_64 rng(20261225);
  int compared = 0;
  for (int trial = 0; trial < 50; ++trial) {
    const Ellipsoid e = random_ellipsoid(rng);
    const ResidualOf residual(e.A, e.b);
    // Counts that end mid-word and mid-vector, and one word exactly.
    const std::size_t n = 64 + static_cast<std::size_t>(trial) * 37 % 1000;
    const std::vector<Eigen::Vector3d> m = samples_around(e, n, rng);
    // The limit at a sample's own residual too: `<=` must hold there in every version.
    for (const double limit : {0.0, 0.01, 0.05, residual(m[n / 2]), 1e308,
                               std::numeric_limits<double>::infinity()}) {
      const std::vector<std::uint64_t> expected = one_at_a_time(residual, m, limit);
      for (const auto& version : within_words_versions()) {
        if (!version.supported) continue;
        std::vector<std::uint64_t> words(expected.size(), 0xA5A5A5A5A5A5A5A5);
        version.run(residual, m.data(), m.size(), limit, words.data());
        ASSERT_EQ(words, expected) << version.isa << ", trial " << trial << ", limit " << limit;
        ++compared;
      }
    }
  }
  EXPECT_GE(compared, 50 * 6);
}

TEST(WithinWords, TheBaselineIsAlwaysBuiltAndSupported) {
  const auto versions = within_words_versions();
  ASSERT_FALSE(versions.empty());
  EXPECT_EQ(std::string(versions.front().isa), "baseline");
  EXPECT_TRUE(versions.front().supported);
}

}  // namespace
