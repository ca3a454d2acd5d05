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

// A verification whose calibrated field is off the target field by more than this factor
// (either way) is no verification: a calibration in counts applied to samples in uT gives a
// ratio of ~0.04 to ~0.1, uT against gauss 100, mG against uT 10, while a changed soft iron
// or a bent mount moves it by tens of percent. 2 sits well between the two.
inline constexpr double kFieldMismatchFactor = 2.0;

// Whether a ratio of two fields is within kFieldMismatchFactor of 1, either way: the rule that
// tells a changed unit (a soft iron, a mount) from samples in another unit, for a verification
// and for a prior's field scale alike.
constexpr bool within_field_factor(double ratio) {
  return ratio <= kFieldMismatchFactor && ratio >= 1 / kFieldMismatchFactor;
}

// The calibrated field is not the calibration's: most likely the samples are in another unit.
// Both sizes are measured: samples far smaller than the calibration's unit land near -K b,
// whose distance from the origin can be close to the target (a hard iron near the field's
// size) while their sphere is tiny; the mean distance holds when the sphere is ill-determined.
struct FieldMismatch {
  double ratio = 1;         // mean calibrated radius (distance from the origin) / target field
  double radius_ratio = 1;  // radius of the calibrated samples' sphere / target field
  double limit = kFieldMismatchFactor;
  double target_field = 1;     // the calibration's, in its unit
  bool radius_judged = false;  // the sphere was determined, so radius_ratio was judged
};

struct Verification {
  SphereFit sphere;  // sphere fit of the calibrated samples
  ResidualStats residuals;
  Coverage coverage;  // directions of the calibrated samples, seen from the origin
  std::size_t samples = 0;
  // Set when the mean calibrated radius or the sphere's radius is more than kFieldMismatchFactor
  // off the target field: then the residuals measure a unit mix-up, not the calibration.
  std::optional<FieldMismatch> field_mismatch;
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

// A sphere fitted to the calibrated samples says their size only when they go round it: a
// sensor held still or turned through a few degrees gives a blob or a patch, whose best sphere
// can be any size (a 5-degree cap of a good calibration: 0.06 of the field; held still: 0.02).
// Then only the mean distance from the origin is judged. Determined: residuals within this
// fraction of the radius (a blob of noise has ~0.4, a rotated sensor its noise, ~0.01) ...
inline constexpr double kDeterminedSphereSpread = 0.1;
// ... and directions seen from the sphere's centre covering at least this fraction of it.
inline constexpr double kDeterminedSphereCoverage = 0.5;

// Whether `sphere`, fitted to samples whose directions from its centre cover `around_center`,
// is determined enough that its radius measures the samples' field.
bool sphere_is_determined(const SphereFit& sphere, const Coverage& around_center);

// The field mismatch of a verification's sphere and residuals against `target_field`, or
// nullopt when its mean calibrated radius, and its sphere's radius if `sphere_determined`, are
// within kFieldMismatchFactor of it.
std::optional<FieldMismatch> field_mismatch(const SphereFit& sphere, const ResidualStats& residuals,
                                            double target_field, bool sphere_determined);

// Applies C = K (m - b) to every sample and judges the result (field_mismatch included). Never
// throws for bad data and never returns NaN: non-finite K, b or samples, or a sphere that
// cannot be fitted, refuse.
VerificationOutcome verify_calibration(const std::vector<Eigen::Vector3d>& samples,
                                       const Eigen::Matrix3d& K, const Eigen::Vector3d& b,
                                       double target_field);

}  // namespace magcal::fit
