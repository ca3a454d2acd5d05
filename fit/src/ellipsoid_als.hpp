// Adjusted least squares (ALS) quadric fit of Kukush, Markovsky & Van Huffel, "Consistent least
// squares fitting of ellipsoids", Numer. Math. 98 (2004) 177-194. Internal to magcal_fit.
//
// The quadric q(x) = phi(x)^T theta over the ten monomials of degree <= 2 is fitted by the null
// vector of Psi(s) = sum_n E_s[phi(x_n) phi(x_n)^T], where every product of monomials is replaced
// by its noise-corrected (Hermite-type) counterpart, so that E[Psi(sigma^2)] equals the noise-free
// scatter matrix. Every entry of Psi(s) is a polynomial in s of degree <= 2 whose coefficients are
// linear in the raw moment sums sum x^a y^b z^c (a+b+c <= 4): one O(N) pass collects them and the
// search for s only needs small symmetric eigenproblems.
#pragma once

#include <array>
#include <cstddef>
#include <optional>

#include <Eigen/Core>

#include "magcal/fit/fit.hpp"

namespace magcal::fit::detail {

// Number of monomials x^a y^b z^c with a+b+c <= 4.
constexpr int kMomentCount = 35;
// Number of monomials of degree <= 2 (the full quadric's basis).
constexpr int kQuadricTerms = 10;

// The sums x^A y^B z^c for c = 0 .. 4-A-B, which lie in a run (the moment table's order: a
// outer, then b, then c), then the runs after it. Unrolled at compile time so the runs' adds
// are independent of one another (the compiler pairs them into vector instructions); each sum
// still gets the one product px[A] py[B] pz[c] it got from the nested loops. Always inlined:
// GCC left some runs as calls, which cost more than the call of add it saved.
template <std::size_t A, std::size_t B>
[[gnu::always_inline]] inline void add_moment_runs(double*& next, const std::array<double, 5>& px,
                                                   const std::array<double, 5>& py,
                                                   const std::array<double, 5>& pz) {
  if constexpr (A + B <= 4) {
    constexpr std::size_t kRun = 5 - A - B;
    const double pab = px[A] * py[B];
    for (std::size_t c = 0; c < kRun; ++c) next[c] += pab * pz[c];
    next += kRun;
    add_moment_runs<A, B + 1>(next, px, py, pz);
  } else if constexpr (A < 4) {
    add_moment_runs<A + 1, 0>(next, px, py, pz);
  }
}

// Raw moment sums of (scaled) samples: sum over samples of x^a y^b z^c, plus the sample count.
struct MomentSums {
  std::array<double, kMomentCount> sum{};
  double count = 0;

  // Adds the sample x with weight +1 (or removes it with weight -1). In the header beside its
  // runs; GCC keeps it a call, and forcing it inline measured slower in bench_fit where the
  // sums stay in memory. A loop over many samples into sums of its own inlines add_here.
  void add(const Eigen::Vector3d& x, double weight = 1.0) { add_here(x, weight); }
  [[gnu::always_inline]] void add_here(const Eigen::Vector3d& x, double weight = 1.0) {
    std::array<double, 5> px{1, x.x(), 0, 0, 0};
    std::array<double, 5> py{1, x.y(), 0, 0, 0};
    std::array<double, 5> pz{weight, weight * x.z(), 0, 0, 0};
    for (std::size_t k = 2; k < 5; ++k) {
      px[k] = px[k - 1] * x.x();
      py[k] = py[k - 1] * x.y();
      pz[k] = pz[k - 1] * x.z();
    }
    double* next = sum.data();
    add_moment_runs<0, 0>(next, px, py, pz);
    count += weight;
  }
  MomentSums& operator+=(const MomentSums& other);
  MomentSums& operator-=(const MomentSums& other);
};

// The sum of x^a y^b z^c (a + b + c <= 4) in `moments`.
double moment_of(const MomentSums& moments, int a, int b, int c);

// Psi(s) = c0 + s c1 + s^2 c2 for the full ten-term basis, divided by the sample count.
struct ScatterPolynomial {
  Eigen::Matrix<double, kQuadricTerms, kQuadricTerms> c0;
  Eigen::Matrix<double, kQuadricTerms, kQuadricTerms> c1;
  Eigen::Matrix<double, kQuadricTerms, kQuadricTerms> c2;
};

ScatterPolynomial build_scatter(const MomentSums& moments);

// Quadric x^T A x + beta^T x + d = 0 found by ALS, in the coordinates of the moments.
struct QuadricSolution {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d beta = Eigen::Vector3d::Zero();
  double d = 0;
  double noise_variance = 0;  // per-axis sigma^2 in the coordinates of the moments
};

enum class AlsFailure { none, no_noise_root, eigen_failure };

struct AlsOutcome {
  std::optional<QuadricSolution> solution;
  AlsFailure failure = AlsFailure::none;
};

// Fits `model` (offset, diagonal or full) to the moments. noise_hint, when given, is the noise
// variance of a closely related data set (a jackknife replicate's parent) and speeds up the root
// search; the answer does not depend on it beyond the root-finding tolerance.
AlsOutcome solve_als(const MomentSums& moments, Model model, std::optional<double> noise_hint);

// An ellipsoid (x - center)^T A (x - center) = 1 with A symmetric positive definite.
struct Ellipsoid {
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
};

// Converts a quadric to an ellipsoid; nullopt when the quadric is not a (real) ellipsoid.
std::optional<Ellipsoid> quadric_to_ellipsoid(const QuadricSolution& quadric);

}  // namespace magcal::fit::detail
