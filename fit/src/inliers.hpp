// Which samples a pass over them takes. Internal to magcal_fit.
//
// Samples in memory are selected by a mask, a bit per sample. Samples read again for each pass
// (sample_passes.hpp) have no place to keep one: they are selected by the rule that made it,
// a residual under one ellipsoid within a limit, tested again as each sample comes by. Both
// select the same samples, since the test computes the same numbers the same way.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "magcal/fit/sample_passes.hpp"

namespace magcal::fit::detail {

// The approximate geometric distance (input units) of a sample from the ellipsoid
// (m - b)^T A (m - b) = 1, as a magnitude: |g - 1| / |grad g| with g(m) = |L (m - b)|,
// L^T L = A. Isotropic sensor noise of sigma gives distances of standard deviation sigma in
// every direction, however strong the soft iron. +inf where it cannot be measured (a sample so
// far out that the arithmetic overflows), so that residuals always order like numbers.
class ResidualOf {
 public:
  ResidualOf(const Eigen::Matrix3d& A, const Eigen::Vector3d& b);

  // Always inlined: GCC kept it a call in the outlier rounds' loops, reloading both matrices
  // for every sample.
  [[gnu::always_inline]] double operator()(const Eigen::Vector3d& m) const {
    return at(m, radius_);
  }

  // Bit j set when operator()(m[j]) <= limit, for count <= 64 samples. The residuals are made
  // in a loop of their own, apart from the test and the bits, which the compiler vectorises:
  // the same operations in the same order, two samples at a time (more in kernels.cpp's wider
  // versions).
  [[gnu::always_inline]] std::uint64_t within_bits(const Eigen::Vector3d* m, std::size_t count,
                                                   double limit) const {
    double r[64];
    const double radius = radius_;
    for (std::size_t j = 0; j < count; ++j) r[j] = at(m[j], radius);
    std::uint64_t bits = 0;
    for (std::size_t j = 0; j < count; ++j) bits |= std::uint64_t{r[j] <= limit} << j;
    return bits;
  }

 private:
  // g = |L d| and |L^T L d| written out in the order Eigen's products and norms take for these
  // fixed sizes (rows 0 and 1 of a product left to right as one packet, row 2 as a sum split in
  // halves), so that the compiler, which does not vectorise over Eigen's own packets, can; the
  // bits are Eigen's. `radius` is radius_ as a value: read from the object only for a sample at
  // the centre, it kept the compiler from computing both sides of the select.
  [[gnu::always_inline]] double at(const Eigen::Vector3d& m, double radius) const {
    const double d0 = m[0] - b_[0];
    const double d1 = m[1] - b_[1];
    const double d2 = m[2] - b_[2];
    const double g = norm_of_product(L_, d0, d1, d2);
    // |grad g| = |L^T L d| / g, so (g - 1) / |grad g| = (g - 1) g / |L^T L d|.
    const double gradient_times_g = norm_of_product(LtL_, d0, d1, d2);
    const double r =
        std::abs((g > 1e-12 && gradient_times_g > 0) ? (g - 1) * g / gradient_times_g : -radius);
    return std::isnan(r) ? std::numeric_limits<double>::infinity() : r;
  }

  [[gnu::always_inline]] static double norm_of_product(const Eigen::Matrix3d& M, double d0,
                                                       double d1, double d2) {
    const double p0 = M(0, 0) * d0 + M(0, 1) * d1 + M(0, 2) * d2;
    const double p1 = M(1, 0) * d0 + M(1, 1) * d1 + M(1, 2) * d2;
    const double p2 = M(2, 0) * d0 + (M(2, 1) * d1 + M(2, 2) * d2);
    return std::sqrt(p0 * p0 + p1 * p1 + p2 * p2);
  }

  Eigen::Matrix3d L_;
  Eigen::Matrix3d LtL_;
  Eigen::Vector3d b_;
  double radius_;  // geometric mean semi-axis: the residual of a sample at the centre
};

class Inliers {
 public:
  static Inliers all() { return Inliers(); }
  static Inliers of_mask(std::vector<bool> mask);
  // The samples m with residual(m) <= limit.
  static Inliers within(const ResidualOf& residual, double limit);
  // The samples m with |m - centre| <= radius (the robust start's pre-trim).
  static Inliers near(const Eigen::Vector3d& centre, double radius);

  bool contains(std::size_t i, const Eigen::Vector3d& m) const {
    switch (kind_) {
      case Kind::all:
        return true;
      case Kind::mask:
        return mask_[i];
      case Kind::within:
        return residual_(m) <= limit_;
      case Kind::near:
        return (m - centre_).squaredNorm() <= limit_;
    }
    return false;
  }

  bool selects_all() const { return kind_ == Kind::all; }

  // The mask, empty unless made from one.
  const std::vector<bool>& mask() const { return mask_; }

  // One pass calling each(i, m) for the selected samples only. The kind is tested once per
  // pass, not per sample: inside contains() the switch kept the passes' loops from being
  // compiled for the one kind they see.
  template <typename Each>
  void for_each_in(const SamplePasses& samples, Each&& each) const {
    switch (kind_) {
      case Kind::all:
        for_each_sample(samples, each);
        return;
      case Kind::mask:
        for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
          if (mask_[i]) each(i, m);
        });
        return;
      case Kind::within:
      case Kind::near:
        for_each_sample(samples, [&](std::size_t i, const Eigen::Vector3d& m) {
          if (contains(i, m)) each(i, m);
        });
        return;
    }
  }

 private:
  enum class Kind { all, mask, within, near };
  Inliers() : residual_(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()) {}

  Kind kind_ = Kind::all;
  std::vector<bool> mask_;
  ResidualOf residual_;
  Eigen::Vector3d centre_ = Eigen::Vector3d::Zero();
  double limit_ = 0;  // within: the residual's; near: the squared radius
};

}  // namespace magcal::fit::detail
