// Sum of x x^T over 3-D points, for the O(N) passes of the fit and of the sphere fits.
#pragma once

#include <Eigen/Core>

namespace magcal::fit::detail {

// Only the upper triangle is summed and mirrored at the end: x_i x_j and x_j x_i are the same
// double (multiplication commutes exactly), so the mirror is the sum of the other. Six scalars,
// not a Matrix3d, so the compiler keeps them in registers across a pass.
class ScatterSum {
 public:
  // Always inlined: a call per sample would load and store every sum again.
  [[gnu::always_inline]] void add(const Eigen::Vector3d& x) {
    s00_ += x(0) * x(0);
    s01_ += x(0) * x(1);
    s02_ += x(0) * x(2);
    s11_ += x(1) * x(1);
    s12_ += x(1) * x(2);
    s22_ += x(2) * x(2);
  }

  // The whole sum, the upper triangle mirrored.
  Eigen::Matrix3d mirrored() const {
    Eigen::Matrix3d sum;
    sum << s00_, s01_, s02_, s01_, s11_, s12_, s02_, s12_, s22_;
    return sum;
  }

 private:
  double s00_ = 0, s01_ = 0, s02_ = 0, s11_ = 0, s12_ = 0, s22_ = 0;
};

}  // namespace magcal::fit::detail
