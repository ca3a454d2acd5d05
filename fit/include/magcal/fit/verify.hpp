// Verification of a calibration on samples it was not fitted to (a second rotation of the same
// unit): the stored K and b are applied unchanged, and the calibrated samples are judged by a
// sphere fit, their residuals against the target field and their coverage. Eigen only, no I/O.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "magcal/fit/fit.hpp"

namespace magcal::fit {

// Statistics of r_i = |K (m_i - b)| - target_field over the samples, in calibrated units.
struct ResidualStats {
  double mean = 0;     // signed mean: > 0 when the samples sit outside the target sphere
  double rms = 0;      // root mean square
  double max_abs = 0;  // largest |r_i|
  double p95_abs = 0;  // 95th percentile of |r_i| (nearest rank)
};

struct Verification {
  SphereFit sphere;  // sphere fit of the calibrated samples
  ResidualStats residuals;
  Coverage coverage;  // directions of the calibrated samples, seen from the origin
  std::size_t samples = 0;
};

struct VerificationRefusal {
  std::string code;  // TOO_FEW_SAMPLES, NON_FINITE_INPUT, DEGENERATE_GEOMETRY, BAD_CALIBRATION
  std::string message;
};

struct VerificationOutcome {
  std::optional<Verification> result;
  std::optional<VerificationRefusal> refusal;  // exactly one of the two is set
  bool ok() const { return result.has_value(); }
};

// Applies C = K (m - b) to every sample and judges the result. Never throws for bad data and
// never returns NaN: non-finite K, b or samples, or a sphere that cannot be fitted, refuse.
VerificationOutcome verify_calibration(const std::vector<Eigen::Vector3d>& samples,
                                       const Eigen::Matrix3d& K, const Eigen::Vector3d& b,
                                       double target_field);

}  // namespace magcal::fit
