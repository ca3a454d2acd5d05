#include "inliers.hpp"

#include <utility>

#include "fit_internal.hpp"

namespace magcal::fit::detail {

ResidualOf::ResidualOf(const Eigen::Matrix3d& A, const Eigen::Vector3d& b)
    : L_(k_from_a(A, Form::symmetric, 1.0).value_or(Eigen::Matrix3d::Identity())),
      LtL_(L_.transpose() * L_),
      b_(b),
      radius_(mean_radius(A)) {}

Inliers Inliers::of_mask(std::vector<bool> mask) {
  Inliers inliers;
  inliers.kind_ = Kind::mask;
  inliers.mask_ = std::move(mask);
  return inliers;
}

Inliers Inliers::within(const ResidualOf& residual, double limit) {
  Inliers inliers;
  inliers.kind_ = Kind::within;
  inliers.residual_ = residual;
  inliers.limit_ = limit;
  return inliers;
}

Inliers Inliers::near(const Eigen::Vector3d& centre, double radius) {
  Inliers inliers;
  inliers.kind_ = Kind::near;
  inliers.centre_ = centre;
  inliers.limit_ = radius * radius;
  return inliers;
}

}  // namespace magcal::fit::detail
