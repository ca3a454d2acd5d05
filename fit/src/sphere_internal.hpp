// Sphere fit and coverage over a selection of samples mapped by K (m - b), without copying them.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <optional>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "inliers.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/sample_passes.hpp"
#include "scatter_sum.hpp"

namespace magcal::fit::detail {

struct SphereWithSpread {
  SphereFit sphere;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of the mapped points, about their mean
};

// The band of a direction whose z over its length is z_over_length (region_of_direction).
inline int band_of(double z_over_length) {
  const int band = static_cast<int>(std::floor((z_over_length + 1.0) / 2.0 * kCoverageBands));
  return std::clamp(band, 0, kCoverageBands - 1);
}

// The sector of longitude of a direction (region_of_direction).
inline int sector_of(const Eigen::Vector3d& direction) {
  const double longitude = std::atan2(direction.y(), direction.x());  // [-pi, pi]
  const int sector = static_cast<int>(
      std::floor((longitude + std::numbers::pi) / (2 * std::numbers::pi) * kCoverageSectors));
  return std::clamp(sector, 0, kCoverageSectors - 1);
}

// Regions hit so far, by region_of_direction's rule. A direction in a band whose sectors are
// all hit changes nothing, so its longitude (an atan2, the costliest part) is not computed, and
// once every region is hit nothing is: on a full sphere that is nearly every sample.
class CoverageCount {
 public:
  [[gnu::always_inline]] void add(const Eigen::Vector3d& direction) {
    if (regions_hit_ == kCoverageRegions) return;
    const double length = direction.norm();
    if (!(length > 0) || !std::isfinite(length)) return;
    const int band = band_of(direction.z() / length);
    auto& hits = band_hits_[static_cast<std::size_t>(band)];
    if (hits == kCoverageSectors) return;
    const auto region = static_cast<std::size_t>(band * kCoverageSectors + sector_of(direction));
    if (!hit_[region]) {
      hit_[region] = true;
      ++hits;
      ++regions_hit_;
    }
  }

  Coverage result() const {
    Coverage coverage;
    coverage.regions_total = kCoverageRegions;
    coverage.hit.assign(static_cast<std::size_t>(kCoverageRegions), false);
    for (std::size_t r = 0; r < hit_.size(); ++r) {
      if (hit_[r]) coverage.hit[r] = true;
    }
    coverage.regions_hit = static_cast<int>(std::count(hit_.begin(), hit_.end(), true));
    coverage.fraction = static_cast<double>(coverage.regions_hit) / kCoverageRegions;
    return coverage;
  }

 private:
  std::array<bool, kCoverageRegions> hit_{};
  std::array<int, kCoverageBands> band_hits_{};
  int regions_hit_ = 0;
};

// The sums of x x^T, x, |x|^2 x and |x|^2 over samples x: the normal equations of the linear
// sphere fit |x|^2 = 2 c.x + k, k = r^2 - |c|^2.
struct SphereMoments {
  double count = 0;
  Eigen::Matrix3d xx = Eigen::Matrix3d::Zero();
  Eigen::Vector3d x = Eigen::Vector3d::Zero();
  Eigen::Vector3d x_r2 = Eigen::Vector3d::Zero();
  double r2 = 0;
};

// One sphere fit of p = K (m - b) in two passes: sums, then distances from the fitted centre.
// The sums are taken about a fixed point `shift` near the mapped samples' mean instead of
// about the mean itself, so they need no pass before them and can ride on another pass; the
// algebraic sphere fit is the same about any point (|x - c|^2 = r^2 is linear in (c, k) with
// rows (2x, 1) however x is shifted), and a point near the mean keeps the sums as well
// conditioned as centred ones. The sums may also come made (solve(SphereMoments)). kIdentity:
// the fit of the raw samples (K = I, b = 0) without the product.
template <bool kIdentity>
class SphereSums {
 public:
  SphereSums(const Eigen::Matrix3d& K, const Eigen::Vector3d& b, const Eigen::Vector3d& shift)
      : K_(K), b_(b), shift_(shift) {}

  [[gnu::always_inline]] Eigen::Vector3d map(const Eigen::Vector3d& m) const {
    if constexpr (kIdentity) {
      return m;
    } else {
      return K_ * (m - b_);
    }
  }

  // Adds x = p - shift to the sums.
  [[gnu::always_inline]] void add(const Eigen::Vector3d& p) {
    const Eigen::Vector3d x = p - shift_;
    const double r2 = x.squaredNorm();
    xx_sum_.add(x);
    x_sum_ += x;
    x_r2_ += r2 * x;
    r2_sum_ += r2;
    ++used_;
  }

  // The sums add() made.
  SphereMoments moments() const {
    SphereMoments m;
    m.count = static_cast<double>(used_);
    m.xx = xx_sum_.mirrored();
    m.x = x_sum_;
    m.x_r2 = x_r2_;
    m.r2 = r2_sum_;
    return m;
  }

  bool solve() { return solve(moments()); }

  // Solves sums of x = p - shift, however they were made.
  bool solve(const SphereMoments& m) {
    moments_ = m;
    if (!(m.count >= 4)) return false;
    const double scale = std::sqrt(m.r2 / m.count);
    if (!(scale > 0) || !std::isfinite(scale)) return false;
    // Scale to O(1) so that the eigenvalue test below is scale-free.
    const double s1 = 1 / scale;
    const double s2 = s1 * s1;
    Eigen::Matrix4d normal;
    normal.topLeftCorner<3, 3>() = 4 * m.xx * s2;
    normal.topRightCorner<3, 1>() = 2 * m.x * s1;
    normal.bottomLeftCorner<1, 3>() = 2 * m.x.transpose() * s1;
    normal(3, 3) = m.count;
    Eigen::Vector4d rhs;
    rhs << 2 * m.x_r2 * s2 * s1, m.r2 * s2;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(normal);
    if (solver.info() != Eigen::Success) return false;
    // Samples on a plane or a line leave the sphere undetermined.
    constexpr double kMinEigenRatio = 1e-10;
    if (!(solver.eigenvalues()(0) > kMinEigenRatio * solver.eigenvalues()(3))) return false;
    const Eigen::Vector4d solution = normal.ldlt().solve(rhs);
    center_ = shift_ + scale * solution.head<3>();
    return true;
  }

  // The distance of the sample m (p = map(m)) from the centre solved, added to the sums of
  // distances; returns p.
  [[gnu::always_inline]] Eigen::Vector3d add_distance(const Eigen::Vector3d& m) {
    const Eigen::Vector3d p = map(m);
    const double distance = (p - center_).norm();
    distance_sum_ += distance;
    distance_sq_sum_ += distance * distance;
    return p;
  }

  std::optional<SphereWithSpread> result() const {
    SphereWithSpread out;
    const double count = moments_.count;
    out.sphere.center = center_;
    out.sphere.radius = distance_sum_ / count;
    out.sphere.radius_std =
        std::sqrt(std::max(0.0, distance_sq_sum_ / count - out.sphere.radius * out.sphere.radius));
    const Eigen::Vector3d mean = moments_.x / count;  // of x, about shift
    out.covariance = moments_.xx / count - mean * mean.transpose();
    if (!out.sphere.center.allFinite() || !std::isfinite(out.sphere.radius) ||
        !std::isfinite(out.sphere.radius_std)) {
      return std::nullopt;
    }
    return out;
  }

 private:
  Eigen::Matrix3d K_;
  Eigen::Vector3d b_;
  Eigen::Vector3d shift_;
  std::size_t used_ = 0;
  ScatterSum xx_sum_;
  Eigen::Vector3d x_sum_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d x_r2_ = Eigen::Vector3d::Zero();
  double r2_sum_ = 0;
  SphereMoments moments_;  // the ones solved
  Eigen::Vector3d center_ = Eigen::Vector3d::Zero();
  double distance_sum_ = 0;
  double distance_sq_sum_ = 0;
};

// Sphere fit of p_i = K (m_i - b) over the selected samples (three passes: the mean, sums,
// distances).
std::optional<SphereWithSpread> fit_sphere_of(const SamplePasses& samples, const Inliers& selected,
                                              const Eigen::Matrix3d& K, const Eigen::Vector3d& b);

// A fit's verification: sphere fits of the selected samples calibrated (K (m - b)) and raw, and
// the coverage of the calibrated ones.
struct VerificationSpheres {
  SphereWithSpread calibrated;
  SphereWithSpread raw;
  Coverage coverage;
};

// The verification's sums, fed one selected sample at a time, then finished by one pass of
// distances. `near` is a point near the raw samples' mean.
class VerificationGather {
 public:
  VerificationGather(const Eigen::Matrix3d& K, const Eigen::Vector3d& b,
                     const Eigen::Vector3d& near)
      : calibrated_(K, b, K * (near - b)), raw_(K, b, near) {}

  // m must be finite (the input check refused the samples otherwise; see
  // verification_spheres).
  [[gnu::always_inline]] void add(const Eigen::Vector3d& m) {
    const Eigen::Vector3d p = calibrated_.map(m);
    calibrated_.add(p);
    coverage_.add(p);
    raw_.add(m);
  }

  // nullopt when a sample was not finite or either sphere fit fails.
  std::optional<VerificationSpheres> finish(const SamplePasses& samples, const Inliers& selected);

 private:
  SphereSums<false> calibrated_;
  SphereSums<true> raw_;
  CoverageCount coverage_;
};

// The verification in two passes (the gather's sums, then its distances).
std::optional<VerificationSpheres> verification_spheres(const SamplePasses& samples,
                                                        const Inliers& selected,
                                                        const Eigen::Matrix3d& K,
                                                        const Eigen::Vector3d& b,
                                                        const Eigen::Vector3d& near);

// The verification of selected samples whose sums are known, about `near`: of K (m - near)
// (`calibrated`) and of m - near (`raw`), as the fit's moment sums give them. One pass, of
// distances and coverage. nullopt when either sphere fit fails.
std::optional<VerificationSpheres> verification_of_sums(
    const SamplePasses& samples, const Inliers& selected, const Eigen::Matrix3d& K,
    const Eigen::Vector3d& b, const Eigen::Vector3d& near, const SphereMoments& calibrated,
    const SphereMoments& raw);

// compute_coverage over the selected samples.
Coverage coverage_of(const SamplePasses& samples, const Inliers& selected,
                     const Eigen::Vector3d& center, const Eigen::Matrix3d& K);

}  // namespace magcal::fit::detail
