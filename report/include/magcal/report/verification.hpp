// The verification JSON: a stored calibration applied to a second rotation's samples
// (fit/verify.hpp), written with the same field names as the result JSON where they mean the
// same thing, so acceptance limits read both alike. No I/O.
#pragma once

#include <cstddef>
#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "magcal/fit/fit.hpp"
#include "magcal/fit/verify.hpp"
#include "magcal/report/report.hpp"
#include "magcal/units.hpp"

namespace magcal::report {

// K, b, the target field and the unit of a result JSON. Throws std::invalid_argument naming
// what is missing or not finite, or a "units" magcal does not write (a result JSON from
// elsewhere is untrusted input).
struct AppliedCalibration {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double target_field = 1;
  Unit units = Unit::unknown;  // "units" of the result; unknown when absent
};
AppliedCalibration calibration_from_json(const nlohmann::json& result_json);

// The prior of fit::fit_with_prior from an earlier result JSON: calibration.K, K_stddev,
// target_field and noise.sigma, and the unit its K applies to ("units"; unknown when absent).
// Throws std::invalid_argument naming what is missing or not finite. Whether the values make a
// usable prior (K invertible, stddev >= 0) is fit_with_prior's check, a refusal.
struct StoredPrior {
  fit::Prior prior;
  fit::FitOptions::Units units = fit::FitOptions::Units::unknown;
};
StoredPrior prior_from_json(const nlohmann::json& result_json);

// {"kind": "verification", "units", "calibration" (the result's, unchanged), "verification"
// {center, radius, radius_std}, "residuals" {mean, rms, max_abs, p95_abs}, "coverage" (as in
// the result JSON), "samples" {"total", and write_input_counts's "skipped_lines" and "overflow",
// what the reading of the samples left out, as the result JSON's}}, and "field_mismatch" {"ratio",
// "radius_ratio", "limit", "message"} when the verification has one (the message names the
// calibration's unit, and calls the samples most likely in another unit only when
// `samples_units`, the unit they were in before any conversion to the calibration's, is not
// known). Throws NonFiniteValueError for a NaN (a bug).
nlohmann::json verification_to_json(const fit::Verification& verification,
                                    const nlohmann::json& result_json,
                                    const InputCounts& input = {},
                                    Unit samples_units = Unit::unknown);

// {"error": {"code", "message"}} for a verification that cannot be made.
nlohmann::json verification_refusal_to_json(const fit::VerificationRefusal& refusal);

}  // namespace magcal::report
