// The verification JSON, and the calibration read back from a result JSON to be verified.
#include <cmath>
#include <cstdio>
#include <string>

#include <Eigen/LU>  // determinant()

#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

double finite_number(const json& value, const std::string& name) {
  if (!value.is_number() || !std::isfinite(value.get<double>()))
    throw std::invalid_argument("result JSON: '" + name + "' is not a finite number");
  return value.get<double>();
}

Eigen::Vector3d vector_of(const json& value, const std::string& name) {
  if (!value.is_array() || value.size() != 3)
    throw std::invalid_argument("result JSON: '" + name + "' is not an array of 3 numbers");
  Eigen::Vector3d out;
  for (Eigen::Index i = 0; i < 3; ++i)
    out[i] =
        finite_number(value[static_cast<std::size_t>(i)], name + "[" + std::to_string(i) + "]");
  return out;
}

// Every number written goes through here (the result JSON's rule: a NaN is a bug, thrown).
double checked(double value, const std::string& name) {
  if (!std::isfinite(value))
    throw NonFiniteValueError("verification field '" + name + "' is not finite");
  return value;
}

Eigen::Matrix3d matrix_of(const json& value, const std::string& name) {
  if (!value.is_array() || value.size() != 3)
    throw std::invalid_argument("result JSON: '" + name + "' is not a 3x3 array");
  Eigen::Matrix3d out;
  for (Eigen::Index r = 0; r < 3; ++r)
    out.row(r) = vector_of(value[static_cast<std::size_t>(r)], name + "[" + std::to_string(r) + "]")
                     .transpose();
  return out;
}

// A K no fit gives: a determinant that is not positive mirrors or collapses the field (the fit's
// K is symmetric positive definite, or upper-triangular with a positive diagonal).
void check_k(const Eigen::Matrix3d& K) {
  if (!(K.determinant() > 0))
    throw std::invalid_argument(
        "result JSON: 'calibration.K' has a determinant that is not positive, which no fit "
        "gives (it would mirror or flatten the field)");
}

// The result's "units", which must be one magcal writes when present.
fit::FitOptions::Units units_of(const json& result) {
  if (!result.contains("units")) return fit::FitOptions::Units::unknown;
  const json& value = result["units"];
  const auto units = value.is_string() ? parse_units(value.get<std::string>()) : std::nullopt;
  if (!units)
    throw std::invalid_argument("result JSON: 'units' " + value.dump() + " is not one of " +
                                unit_names() + " or unknown");
  return *units;
}

// Says what the ratio means; the remedy is the caller's (a command line option, a session).
// Samples whose unit is known were converted to the calibration's (or were in it already): then
// the unit is not what differs.
std::string field_mismatch_message(const fit::FieldMismatch& mismatch, Unit calibration_units,
                                   Unit samples_units) {
  std::string cause;
  if (calibration_units == Unit::unknown || samples_units == Unit::unknown) {
    cause = "the samples are most likely in another unit than the calibration (" +
            (calibration_units == Unit::unknown
                 ? std::string("its unit is not recorded")
                 : std::string("it is in ") + to_string(calibration_units)) +
            ")";
  } else {
    cause = std::string("the samples are in ") + to_string(samples_units) +
            (samples_units == calibration_units ? std::string(" as the calibration is")
                                                : std::string(", converted to the calibration's ") +
                                                      to_string(calibration_units)) +
            ", so they are another unit's samples or the calibration is not theirs";
  }
  char text[320];
  if (mismatch.radius_judged) {
    std::snprintf(text, sizeof text,
                  "the calibrated samples lie on a sphere of %.4g times the calibration's target "
                  "field %g, at a mean distance of %.4g times it from the origin: ",
                  mismatch.radius_ratio, mismatch.target_field, mismatch.ratio);
  } else {  // held still or turned a little: their sphere says nothing, their distance does
    std::snprintf(text, sizeof text,
                  "the calibrated samples lie at a mean distance of %.4g times the "
                  "calibration's target field %g from the origin: ",
                  mismatch.ratio, mismatch.target_field);
  }
  return text + cause;
}

}  // namespace

StoredPrior prior_from_json(const json& result) {
  if (!result.is_object() || !result.contains("calibration") || !result["calibration"].is_object())
    throw std::invalid_argument("not a magcal result JSON (no 'calibration' object)");
  const json& calibration = result["calibration"];
  StoredPrior out;
  for (const char* key : {"K", "K_stddev", "target_field"})
    if (!calibration.contains(key))
      throw std::invalid_argument(std::string("result JSON has no 'calibration.") + key + "'");
  if (calibration.value("model", json()) == "offset")
    throw std::invalid_argument(
        "the result is an offset-model fit: its K holds no soft iron to keep (a prior is a full "
        "or diagonal calibration)");
  out.prior.K = matrix_of(calibration["K"], "calibration.K");
  check_k(out.prior.K);
  out.prior.K_stddev = matrix_of(calibration["K_stddev"], "calibration.K_stddev");
  out.prior.target_field = finite_number(calibration["target_field"], "calibration.target_field");
  if (result.contains("noise") && result["noise"].is_object() && result["noise"].contains("sigma"))
    out.prior.noise_sigma = finite_number(result["noise"]["sigma"], "noise.sigma");
  out.units = units_of(result);
  return out;
}

AppliedCalibration calibration_from_json(const json& result) {
  if (!result.is_object() || !result.contains("calibration") || !result["calibration"].is_object())
    throw std::invalid_argument("result JSON has no 'calibration' object");
  const json& calibration = result["calibration"];
  AppliedCalibration out;
  if (!calibration.contains("K") || !calibration["K"].is_array() || calibration["K"].size() != 3)
    throw std::invalid_argument("result JSON: 'calibration.K' is not a 3x3 array");
  for (Eigen::Index r = 0; r < 3; ++r)
    out.K.row(r) = vector_of(calibration["K"][static_cast<std::size_t>(r)],
                             "calibration.K[" + std::to_string(r) + "]")
                       .transpose();
  check_k(out.K);
  out.units = units_of(result);
  if (!calibration.contains("b")) throw std::invalid_argument("result JSON has no 'calibration.b'");
  out.b = vector_of(calibration["b"], "calibration.b");
  if (calibration.contains("target_field")) {
    out.target_field = finite_number(calibration["target_field"], "calibration.target_field");
    if (out.target_field <= 0)
      throw std::invalid_argument("result JSON: 'calibration.target_field' is not positive");
  }
  return out;
}

json verification_to_json(const fit::Verification& v, const json& result, const InputCounts& input,
                          Unit samples_units) {
  std::string hit;
  hit.reserve(v.coverage.hit.size());
  for (bool region_hit : v.coverage.hit) hit.push_back(region_hit ? '1' : '0');
  json center = json::array();
  for (Eigen::Index i = 0; i < 3; ++i)
    center.push_back(checked(v.sphere.center[i], "verification.center"));
  json out = {
      {"magcal_version", MAGCAL_VERSION},
      {"kind", "verification"},
      {"units", result.value("units", std::string("unknown"))},
      {"calibration", result.at("calibration")},
      {"verification",
       {{"center", center},
        {"radius", checked(v.sphere.radius, "verification.radius")},
        {"radius_std", checked(v.sphere.radius_std, "verification.radius_std")}}},
      {"residuals",
       {{"mean", checked(v.residuals.mean, "residuals.mean")},
        {"rms", checked(v.residuals.rms, "residuals.rms")},
        {"max_abs", checked(v.residuals.max_abs, "residuals.max_abs")},
        {"p95_abs", checked(v.residuals.p95_abs, "residuals.p95_abs")}}},
      {"coverage",
       {{"fraction", checked(v.coverage.fraction, "coverage.fraction")},
        {"regions_total", v.coverage.regions_total},
        {"regions_hit", v.coverage.regions_hit},
        {"bands", fit::kCoverageBands},
        {"sectors", fit::kCoverageSectors},
        {"hit", hit}}},
      {"samples", {{"total", v.samples}}},
  };
  write_input_counts(out["samples"], input);
  if (v.field_mismatch)
    out["field_mismatch"] = {
        {"ratio", checked(v.field_mismatch->ratio, "field_mismatch.ratio")},
        {"radius_ratio", checked(v.field_mismatch->radius_ratio, "field_mismatch.radius_ratio")},
        {"limit", v.field_mismatch->limit},
        {"message", field_mismatch_message(*v.field_mismatch, units_of(result), samples_units)}};
  return out;
}

json verification_refusal_to_json(const fit::VerificationRefusal& refusal) {
  return error_json(refusal.code, refusal.message);
}

}  // namespace magcal::report
