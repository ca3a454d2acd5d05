// A stored calibration applied unchanged to new samples: sphere, residuals, coverage.
#include <algorithm>
#include <cmath>

#include <Eigen/LU>  // determinant()

#include "inliers.hpp"
#include "magcal/fit/sample_passes.hpp"
#include "magcal/fit/verify.hpp"
#include "sphere_internal.hpp"

namespace magcal::fit {
namespace {

VerificationOutcome refuse(const char* code, std::string message) {
  VerificationOutcome outcome;
  outcome.refusal = VerificationRefusal{code, std::move(message)};
  return outcome;
}

}  // namespace

std::optional<FieldMismatch> field_mismatch(const SphereFit& sphere, const ResidualStats& residuals,
                                            double target_field, bool sphere_determined) {
  // r_i = |C_i| - target, so the mean radius is the target plus the mean residual.
  const double ratio = (target_field + residuals.mean) / target_field;
  const double radius_ratio = sphere.radius / target_field;
  if (within_field_factor(ratio) && (!sphere_determined || within_field_factor(radius_ratio)))
    return std::nullopt;
  return FieldMismatch{ratio, radius_ratio, kFieldMismatchFactor, target_field, sphere_determined};
}

bool sphere_is_determined(const SphereFit& sphere, const Coverage& around_center) {
  return sphere.radius_std <= kDeterminedSphereSpread * sphere.radius &&
         around_center.fraction >= kDeterminedSphereCoverage;
}

VerificationOutcome verify_calibration(const std::vector<Eigen::Vector3d>& samples,
                                       const Eigen::Matrix3d& K, const Eigen::Vector3d& b,
                                       double target_field) {
  if (!K.allFinite() || !b.allFinite() || !std::isfinite(target_field) || target_field <= 0)
    return refuse("BAD_CALIBRATION", "the calibration holds a non-finite K, b or target field");
  // A singular K maps the samples onto a plane: the verification sphere would mean nothing.
  if (!(std::abs(K.determinant()) > 0))
    return refuse("BAD_CALIBRATION", "the calibration's K is singular");
  // The sphere fit needs 4 samples at least; fewer cannot say anything about a calibration.
  if (samples.size() < 4)
    return refuse("TOO_FEW_SAMPLES",
                  "verification needs at least 4 samples, got " + std::to_string(samples.size()));
  for (const Eigen::Vector3d& m : samples) {
    if (!m.allFinite()) return refuse("NON_FINITE_INPUT", "a sample is NaN or infinite");
  }
  // The sphere of K (m - b), each calibrated sample made as a pass reaches it: no calibrated
  // copy of the samples (72 MB for 3,000,000) is held beside them.
  const auto fitted = detail::fit_sphere_of(SampleVector(samples), detail::Inliers::all(), K, b);
  const std::optional<SphereFit> sphere =
      fitted ? std::optional<SphereFit>(fitted->sphere) : std::nullopt;
  if (!sphere || !sphere->center.allFinite() || !std::isfinite(sphere->radius) ||
      !std::isfinite(sphere->radius_std))
    return refuse("DEGENERATE_GEOMETRY",
                  "the calibrated samples do not determine a sphere (on a plane or a line?)");

  Verification v;
  v.sphere = *sphere;
  v.samples = samples.size();
  std::vector<double> magnitudes;
  magnitudes.reserve(samples.size());
  double sum = 0, sum_sq = 0;
  for (const Eigen::Vector3d& m : samples) {
    const double r = (K * (m - b)).norm() - target_field;
    sum += r;
    sum_sq += r * r;
    magnitudes.push_back(std::abs(r));
  }
  const double n = static_cast<double>(samples.size());
  v.residuals.mean = sum / n;
  v.residuals.rms = std::sqrt(sum_sq / n);
  std::sort(magnitudes.begin(), magnitudes.end());
  v.residuals.max_abs = magnitudes.back();
  // Nearest rank: the smallest value with at least 95 % of the samples at or below it.
  const auto rank = static_cast<std::size_t>(std::ceil(0.95 * n));
  v.residuals.p95_abs = magnitudes[std::max<std::size_t>(rank, 1) - 1];
  v.coverage = compute_coverage(samples, b, K);
  if (!std::isfinite(v.residuals.rms) || !std::isfinite(v.residuals.max_abs))
    return refuse("NON_FINITE_INPUT", "the calibrated samples overflow");
  // The sphere's own centre, in the samples' frame: K (m - b) - c = K (m - (b + K^-1 c)).
  const Coverage around_center = compute_coverage(samples, b + K.inverse() * v.sphere.center, K);
  v.field_mismatch = field_mismatch(v.sphere, v.residuals, target_field,
                                    sphere_is_determined(v.sphere, around_center));
  return {v, std::nullopt};
}

}  // namespace magcal::fit
