#include "ellipsoid_als.hpp"

#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

namespace magcal::fit::detail {
namespace {

struct MomentTable {
  // index[a][b][c] = position of sum x^a y^b z^c in MomentSums::sum, -1 when a+b+c > 4.
  std::array<std::array<std::array<int, 5>, 5>, 5> index{};
  std::array<std::array<int, 3>, kMomentCount> exponent{};
};

constexpr MomentTable make_moment_table() {
  MomentTable table{};
  int next = 0;
  for (int a = 0; a <= 4; ++a) {
    for (int b = 0; b <= 4; ++b) {
      for (int c = 0; c <= 4; ++c) {
        if (a + b + c <= 4) {
          table.index[static_cast<std::size_t>(a)][static_cast<std::size_t>(b)]
                     [static_cast<std::size_t>(c)] = next;
          table.exponent[static_cast<std::size_t>(next)] = {a, b, c};
          ++next;
        } else {
          table.index[static_cast<std::size_t>(a)][static_cast<std::size_t>(b)]
                     [static_cast<std::size_t>(c)] = -1;
        }
      }
    }
  }
  return table;
}

constexpr MomentTable kMoments = make_moment_table();

std::size_t moment_index(int a, int b, int c) {
  return static_cast<std::size_t>(kMoments.index[static_cast<std::size_t>(
      a)][static_cast<std::size_t>(b)][static_cast<std::size_t>(c)]);
}

}  // namespace

double moment_of(const MomentSums& moments, int a, int b, int c) {
  return moments.sum[moment_index(a, b, c)];
}

namespace {

// Exponents of the full quadric's monomials: x^2, y^2, z^2, xy, xz, yz, x, y, z, 1.
constexpr std::array<std::array<int, 3>, kQuadricTerms> kQuadricExponents = {{
    {2, 0, 0},
    {0, 2, 0},
    {0, 0, 2},
    {1, 1, 0},
    {1, 0, 1},
    {0, 1, 1},
    {1, 0, 0},
    {0, 1, 0},
    {0, 0, 1},
    {0, 0, 0},
}};

// Hermite-type corrections for Gaussian noise of variance s: E[h_k(x + e)] = x^k with
// h_k(x) = sum_j kHermite[k][j] s^j x^(k-2j):
// h0 = 1, h1 = x, h2 = x^2 - s, h3 = x^3 - 3 s x, h4 = x^4 - 6 s x^2 + 3 s^2.
// Independent noise per axis makes the correction of x^a y^b z^c the product h_a h_b h_c.
constexpr double kHermite[5][3] = {
    {1, 0, 0}, {1, 0, 0}, {1, -1, 0}, {1, -3, 0}, {1, -6, 3},
};

// Corrected sum of x^a y^b z^c as a polynomial in s: coefficients of s^0, s^1, s^2.
std::array<double, 3> corrected_moment(const MomentSums& m, int a, int b, int c) {
  std::array<double, 3> poly{};
  for (int ja = 0; 2 * ja <= a; ++ja) {
    for (int jb = 0; 2 * jb <= b; ++jb) {
      for (int jc = 0; 2 * jc <= c; ++jc) {
        const double coefficient = kHermite[a][ja] * kHermite[b][jb] * kHermite[c][jc];
        poly[static_cast<std::size_t>(ja + jb + jc)] +=
            coefficient * m.sum[moment_index(a - 2 * ja, b - 2 * jb, c - 2 * jc)];
      }
    }
  }
  return poly;
}

// The number of parameters of each model's basis (model_basis).
template <Model M>
constexpr int kModelTerms = M == Model::offset     ? 5
                            : M == Model::diagonal ? 7
                                                   : kQuadricTerms;

template <int N>
using Square = Eigen::Matrix<double, N, N>;

// Maps a model's parameters to the full quadric's ten coefficients: theta_full = B theta_model.
// The cross terms carry sqrt(2) so that |theta| over the quadratic part equals |A|_F, which makes
// the constraint |theta| = 1 independent of the orientation of the axes. Fixed sizes: a solve
// makes dozens of eigendecompositions, and dynamic ones spent as long in allocation and size
// checks as in the arithmetic.
template <Model M>
Eigen::Matrix<double, kQuadricTerms, kModelTerms<M>> model_basis() {
  Eigen::Matrix<double, kQuadricTerms, kModelTerms<M>> basis;
  basis.setZero();
  if constexpr (M == Model::offset) {
    // x^2 + y^2 + z^2 (scaled so |A|_F = theta_0), x, y, z, 1
    const double third = 1.0 / std::sqrt(3.0);
    basis(0, 0) = third;
    basis(1, 0) = third;
    basis(2, 0) = third;
    for (int k = 0; k < 4; ++k) basis(6 + k, 1 + k) = 1;
  } else if constexpr (M == Model::diagonal) {
    // x^2, y^2, z^2, x, y, z, 1
    for (int k = 0; k < 3; ++k) basis(k, k) = 1;
    for (int k = 0; k < 4; ++k) basis(6 + k, 3 + k) = 1;
  } else {
    const double sqrt2 = std::sqrt(2.0);
    basis.setIdentity();
    basis(3, 3) = sqrt2;
    basis(4, 4) = sqrt2;
    basis(5, 5) = sqrt2;
  }
  return basis;
}

template <int N>
struct EigenAtNoise {
  double lambda = 0;      // smallest eigenvalue of Psi(s)
  double derivative = 0;  // d lambda / d s (first-order perturbation)
  Eigen::Matrix<double, N, 1> vector = Eigen::Matrix<double, N, 1>::Zero();
  bool ok = false;
};

template <int N>
class NoiseRootSearch {
 public:
  NoiseRootSearch(const Square<N>& c0, const Square<N>& c1, const Square<N>& c2)
      : c0_(c0), c1_(c1), c2_(c2) {}

  // For the steps that use the sign alone: whether lambda_min(Psi(s)) > floor; nullopt when
  // Psi(s) is not finite. A Cholesky factorisation of Psi(s) - floor I decides: it exists exactly
  // when that matrix is positive definite, and it is backward stable, so it agrees with the
  // eigenvalue's sign wherever lambda_min - floor is above rounding (~1e-15 |Psi|), which no
  // eigensolve resolves either, at a small part of an eigendecomposition's cost.
  std::optional<bool> positive_at(double s, double floor = 0) const {
    const Square<N> psi = c0_ + s * c1_ + (s * s) * c2_ - floor * Square<N>::Identity();
    if (!psi.allFinite()) return std::nullopt;
    return Eigen::LLT<Square<N>>(psi).info() == Eigen::Success;
  }

  EigenAtNoise<N> at(double s) const {
    EigenAtNoise<N> out;
    const Square<N> psi = c0_ + s * c1_ + (s * s) * c2_;
    const Eigen::SelfAdjointEigenSolver<Square<N>> solver(psi);
    if (solver.info() != Eigen::Success) return out;
    out.lambda = solver.eigenvalues()(0);
    out.vector = solver.eigenvectors().col(0);
    out.derivative = out.vector.dot((c1_ + (2 * s) * c2_) * out.vector);
    out.ok = std::isfinite(out.lambda) && std::isfinite(out.derivative);
    return out;
  }

 private:
  Square<N> c0_, c1_, c2_;
};

}  // namespace

MomentSums& MomentSums::operator+=(const MomentSums& other) {
  for (std::size_t i = 0; i < sum.size(); ++i) sum[i] += other.sum[i];
  count += other.count;
  return *this;
}

MomentSums& MomentSums::operator-=(const MomentSums& other) {
  for (std::size_t i = 0; i < sum.size(); ++i) sum[i] -= other.sum[i];
  count -= other.count;
  return *this;
}

ScatterPolynomial build_scatter(const MomentSums& moments) {
  ScatterPolynomial psi;
  const double inv_count = moments.count > 0 ? 1.0 / moments.count : 0.0;
  for (int i = 0; i < kQuadricTerms; ++i) {
    for (int j = i; j < kQuadricTerms; ++j) {
      const auto& ei = kQuadricExponents[static_cast<std::size_t>(i)];
      const auto& ej = kQuadricExponents[static_cast<std::size_t>(j)];
      const auto poly = corrected_moment(moments, ei[0] + ej[0], ei[1] + ej[1], ei[2] + ej[2]);
      psi.c0(i, j) = psi.c0(j, i) = poly[0] * inv_count;
      psi.c1(i, j) = psi.c1(j, i) = poly[1] * inv_count;
      psi.c2(i, j) = psi.c2(j, i) = poly[2] * inv_count;
    }
  }
  return psi;
}

namespace {

template <Model M>
AlsOutcome solve_in_basis(const ScatterPolynomial& full, std::optional<double> noise_hint) {
  constexpr int N = kModelTerms<M>;
  AlsOutcome outcome;
  const auto basis = model_basis<M>();
  // The full model's basis is diagonal: its rows and columns scaled, the product's bits (one
  // non-zero term an entry), without the blocked product, which at this size spent ten times
  // the arithmetic packing its operands (a fifth of a 200-line fit's instructions).
  const auto project = [&basis](const Square<kQuadricTerms>& c) -> Square<N> {
    if constexpr (M == Model::full) {
      return basis.diagonal().asDiagonal() * c * basis.diagonal().asDiagonal();
    } else {
      return basis.transpose() * c * basis;
    }
  };
  const Square<N> c0 = project(full.c0);
  const Square<N> c1 = project(full.c1);
  const Square<N> c2 = project(full.c2);
  const NoiseRootSearch<N> search(c0, c1, c2);

  // Psi(0) is positive semi-definite; its largest eigenvalue sets the scale of "zero".
  const double scale = c0.norm();
  if (!std::isfinite(scale) || scale <= 0) {
    outcome.failure = AlsFailure::eigen_failure;
    return outcome;
  }
  const double zero_tolerance = 1e-14 * scale;
  // In scaled coordinates (samples centred, radius ~1) a per-axis noise variance above 1 would
  // mean noise larger than the field itself: no such root is physical.
  constexpr double kMaxNoiseVariance = 1.0;

  const std::optional<bool> noisy = search.positive_at(0, zero_tolerance);
  if (!noisy) {
    outcome.failure = AlsFailure::eigen_failure;
    return outcome;
  }
  double root = 0;
  EigenAtNoise<N> at_root;
  if (*noisy) {
    // Bracket the smallest root: lo has lambda > 0, hi has lambda <= 0.
    double lo = 0;
    double hi = 0;
    bool bracketed = false;
    if (noise_hint && *noise_hint > 0 && *noise_hint < kMaxNoiseVariance) {
      double guess_lo = *noise_hint * 0.5;
      double guess_hi = *noise_hint * 2.0;
      std::optional<bool> lo_positive = search.positive_at(guess_lo);
      while (lo_positive && !*lo_positive && guess_lo > 1e-300) {
        guess_hi = guess_lo;
        guess_lo *= 0.25;
        lo_positive = search.positive_at(guess_lo);
      }
      std::optional<bool> hi_positive = search.positive_at(guess_hi);
      while (hi_positive && *hi_positive && guess_hi < kMaxNoiseVariance) {
        guess_lo = guess_hi;
        guess_hi *= 4;
        hi_positive = search.positive_at(guess_hi);
      }
      if (lo_positive && hi_positive && *lo_positive && !*hi_positive) {
        lo = guess_lo;
        hi = guess_hi;
        bracketed = true;
      }
    }
    if (!bracketed) {
      // Scan upward in steps of sqrt(10) so that the first (smallest) root is bracketed.
      double s = 1e-14;
      while (s <= kMaxNoiseVariance) {
        const std::optional<bool> positive = search.positive_at(s);
        if (!positive) {
          outcome.failure = AlsFailure::eigen_failure;
          return outcome;
        }
        if (!*positive) {
          hi = s;
          bracketed = true;
          break;
        }
        lo = s;
        s *= std::sqrt(10.0);
      }
    }
    if (!bracketed) {
      outcome.failure = AlsFailure::no_noise_root;
      return outcome;
    }
    // Safeguarded Newton: lambda_min(s) is smooth near a simple root. From the hint when it
    // lies in the bracket: a replicate's root is its parent's within a few per cent.
    double x = noise_hint && *noise_hint > lo && *noise_hint < hi ? *noise_hint : 0.5 * (lo + hi);
    for (int iteration = 0; iteration < 200; ++iteration) {
      const EigenAtNoise<N> e = search.at(x);
      if (!e.ok) {
        outcome.failure = AlsFailure::eigen_failure;
        return outcome;
      }
      at_root = e;
      root = x;
      if (e.lambda > 0) {
        lo = x;
      } else {
        hi = x;
      }
      if (std::abs(e.lambda) <= zero_tolerance || hi - lo <= 1e-13 * hi) break;
      double next = e.derivative < 0 ? x - e.lambda / e.derivative : 0.5 * (lo + hi);
      if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
      if (std::abs(next - x) <= 1e-15 * x) break;
      x = next;
    }
  } else {
    at_root = search.at(0);
    if (!at_root.ok) {
      outcome.failure = AlsFailure::eigen_failure;
      return outcome;
    }
  }

  const Eigen::Matrix<double, kQuadricTerms, 1> theta = basis * at_root.vector;
  QuadricSolution q;
  q.A << theta(0), theta(3) / 2, theta(4) / 2,  //
      theta(3) / 2, theta(1), theta(5) / 2,     //
      theta(4) / 2, theta(5) / 2, theta(2);
  q.beta << theta(6), theta(7), theta(8);
  q.d = theta(9);
  q.noise_variance = root;
  if (!q.A.allFinite() || !q.beta.allFinite() || !std::isfinite(q.d)) {
    outcome.failure = AlsFailure::eigen_failure;
    return outcome;
  }
  outcome.solution = q;
  return outcome;
}

}  // namespace

AlsOutcome solve_als(const MomentSums& moments, Model model, std::optional<double> noise_hint) {
  const ScatterPolynomial full = build_scatter(moments);
  switch (model) {
    case Model::offset:
      return solve_in_basis<Model::offset>(full, noise_hint);
    case Model::diagonal:
      return solve_in_basis<Model::diagonal>(full, noise_hint);
    case Model::full:
    case Model::automatic:
      break;
  }
  return solve_in_basis<Model::full>(full, noise_hint);
}

std::optional<Ellipsoid> quadric_to_ellipsoid(const QuadricSolution& quadric) {
  Eigen::Matrix3d A = quadric.A;
  Eigen::Vector3d beta = quadric.beta;
  double d = quadric.d;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(A);
  if (solver.info() != Eigen::Success) return std::nullopt;
  Eigen::Vector3d eigenvalues = solver.eigenvalues();
  if (eigenvalues(2) < 0) {  // all negative: the same quadric with the opposite sign
    A = -A;
    beta = -beta;
    d = -d;
    eigenvalues = -eigenvalues.reverse().eval();
  }
  // A must be definite; a nearly singular A is an elongated cylinder, not an ellipsoid.
  if (!(eigenvalues(0) > 1e-10 * eigenvalues(2))) return std::nullopt;
  const Eigen::Vector3d center = -0.5 * A.llt().solve(beta);
  const double level = center.dot(A * center) - d;
  if (!(level > 0) || !std::isfinite(level)) return std::nullopt;  // empty (imaginary) ellipsoid
  Ellipsoid e;
  e.A = A / level;
  e.center = center;
  if (!e.A.allFinite() || !e.center.allFinite()) return std::nullopt;
  return e;
}

}  // namespace magcal::fit::detail
