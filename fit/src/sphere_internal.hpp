// Sphere fit and coverage over a selection of samples mapped by K (m - b), without copying them.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "inliers.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/fit/sample_passes.hpp"

namespace magcal::fit::detail {

struct SphereWithSpread {
  SphereFit sphere;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of the mapped points, about their mean
};

// Sphere fit of p_i = K (m_i - b) over the selected samples.
std::optional<SphereWithSpread> fit_sphere_of(const SamplePasses& samples, const Inliers& selected,
                                              const Eigen::Matrix3d& K, const Eigen::Vector3d& b);

// A fit's verification: sphere fits of the selected samples calibrated (K (m - b)) and raw, and
// the coverage of the calibrated ones, from three passes over the samples instead of seven.
struct VerificationSpheres {
  SphereWithSpread calibrated;
  SphereWithSpread raw;
  Coverage coverage;
};

// nullopt when either sphere fit fails (fit_sphere_of).
std::optional<VerificationSpheres> verification_spheres(const SamplePasses& samples,
                                                        const Inliers& selected,
                                                        const Eigen::Matrix3d& K,
                                                        const Eigen::Vector3d& b);

// compute_coverage over the selected samples.
Coverage coverage_of(const SamplePasses& samples, const Inliers& selected,
                     const Eigen::Vector3d& center, const Eigen::Matrix3d& K);

}  // namespace magcal::fit::detail
