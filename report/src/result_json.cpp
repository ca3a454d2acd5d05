// The result JSON shared by `magcal fit` and the daemon's /result (shape: README.md).
#include <cmath>
#include <string>

#include "magcal/report/report.hpp"

namespace magcal::report {
namespace {

using nlohmann::json;

// Every number goes through here: a NaN or Inf in a result is a bug upstream, so it is thrown
// (naming the field) rather than printed as null or as a number that means nothing.
double checked(double value, const std::string& name) {
  if (!std::isfinite(value)) {
    throw NonFiniteValueError("result field '" + name + "' is not finite (" +
                              std::to_string(value) + ")");
  }
  return value;
}

json vector_json(const Eigen::Vector3d& v, const std::string& name) {
  json out = json::array();
  for (Eigen::Index i = 0; i < 3; ++i) {
    out.push_back(checked(v[i], name + "[" + std::to_string(i) + "]"));
  }
  return out;
}

json matrix_json(const Eigen::Matrix3d& m, const std::string& name) {
  json out = json::array();
  for (Eigen::Index r = 0; r < 3; ++r) {
    json row = json::array();
    for (Eigen::Index c = 0; c < 3; ++c) {
      row.push_back(
          checked(m(r, c), name + "[" + std::to_string(r) + "][" + std::to_string(c) + "]"));
    }
    out.push_back(row);
  }
  return out;
}

json sphere_json(const fit::SphereFit& sphere, const std::string& name) {
  return {{"center", vector_json(sphere.center, name + ".center")},
          {"radius", checked(sphere.radius, name + ".radius")},
          {"radius_std", checked(sphere.radius_std, name + ".radius_std")}};
}

}  // namespace

json result_to_json(const fit::FitResult& result, const ResultContext& context) {
  json calibration = {
      {"model", fit::to_string(result.model)},
      {"form", fit::to_string(result.form)},
      {"K", matrix_json(result.K, "calibration.K")},
      {"b", vector_json(result.b, "calibration.b")},
      {"K_stddev", matrix_json(result.K_stddev, "calibration.K_stddev")},
      {"b_stddev", vector_json(result.b_stddev, "calibration.b_stddev")},
      {"field_radius", checked(result.field_radius, "calibration.field_radius")},
      {"field_radius_stddev",
       checked(result.field_radius_stddev, "calibration.field_radius_stddev")},
      {"target_field", checked(result.target_field, "calibration.target_field")},
      {"stddev_method", "jackknife"},
      {"jackknife_groups", result.jackknife_groups},
  };

  std::string hit;
  hit.reserve(result.coverage.hit.size());
  for (bool region_hit : result.coverage.hit) hit.push_back(region_hit ? '1' : '0');
  json coverage = {
      {"fraction", checked(result.coverage.fraction, "coverage.fraction")},
      {"regions_total", result.coverage.regions_total},
      {"regions_hit", result.coverage.regions_hit},
      {"bands", fit::kCoverageBands},
      {"sectors", fit::kCoverageSectors},
      {"hit", hit},
  };

  json issues = json::array();
  for (const fit::Issue& issue : result.issues) {
    issues.push_back({{"code", fit::to_string(issue.code)}, {"message", issue.message}});
  }

  json out = {
      {"magcal_version", MAGCAL_VERSION},
      {"model_equation", "C = K (m - b)"},
      {"units", to_string(context.units)},
      {"calibration", calibration},
      {"verification", sphere_json(result.verification, "verification")},
      {"uncalibrated", sphere_json(result.uncalibrated, "uncalibrated")},
      {"noise", {{"sigma", checked(result.noise_sigma, "noise.sigma")}}},
      {"coverage", coverage},
      {"samples",
       {{"total", result.samples_total},
        {"used", result.samples_used},
        {"outliers", result.outliers}}},
      {"quality",
       {{"verdict", fit::to_string(result.verdict)},
        {"issues", issues},
        {"condition_number", checked(result.condition_number, "quality.condition_number")},
        {"relative_stddev", checked(result.relative_stddev, "quality.relative_stddev")}}},
  };
  // What a prior that no longer fits asks for, decided by the fit (fit/README.md, "Prior").
  if (result.prior_remedy) out["quality"]["prior_remedy"] = fit::to_string(*result.prior_remedy);
  write_input_counts(out["samples"], context.input);
  if (context.chip) out["chip"] = *context.chip;  // the exports' default driver
  if (context.chip && context.chip_source) out["chip_source"] = to_string(*context.chip_source);
  if (context.units == Units::counts)
    out["gain_code"] = context.gain_code ? json(*context.gain_code) : json(nullptr);
  return out;
}

void write_input_counts(json& samples, const InputCounts& counts) {
  samples["skipped_lines"] = counts.skipped_lines;
  samples["overflow"] = counts.overflow;
}

json error_json(const std::string& code, const std::string& message) {
  return {{"error", {{"code", code}, {"message", message}}}};
}

json refusal_to_json(const fit::FitRefusal& refusal) {
  return error_json(fit::to_string(refusal.code), refusal.message);
}

namespace {

// A prior, a calibration and the units are the request's and the store's, the same for every
// rotation; only a sample too large to convert is the samples'.
struct InputRefusalRow {
  InputRefusal refusal;
  const char* code;
  bool depends_on_samples;
};
constexpr InputRefusalRow kInputRefusals[] = {
    {InputRefusal::bad_prior, "BAD_PRIOR", false},
    {InputRefusal::prior_units, "PRIOR_UNITS", false},
    {InputRefusal::prior_gain, "PRIOR_GAIN", false},
    {InputRefusal::units_mismatch, "UNITS_MISMATCH", false},
    {InputRefusal::gain_mismatch, "GAIN_MISMATCH", false},
    {InputRefusal::samples_out_of_range, "SAMPLES_OUT_OF_RANGE", true},
    {InputRefusal::bad_calibration, "BAD_CALIBRATION", false},
};

}  // namespace

const char* to_string(InputRefusal refusal) {
  for (const InputRefusalRow& row : kInputRefusals)
    if (row.refusal == refusal) return row.code;
  return "BAD_INPUT";
}

bool refusal_depends_on_samples(const std::string& code) {
  if (const auto fit_code = fit::parse_refusal_code(code))
    return fit::depends_on_samples(*fit_code);
  for (const InputRefusalRow& row : kInputRefusals)
    if (code == row.code) return row.depends_on_samples;
  if (const auto refusal = parse_export_refusal(code)) return depends_on_samples(*refusal);
  return true;
}

std::string setup_refusal_names() {
  std::string out = fit::refusal_names(false);
  for (const InputRefusalRow& row : kInputRefusals)
    if (!row.depends_on_samples) out += (out.empty() ? "" : ", ") + std::string(row.code);
  const std::string exports = export_refusal_names(false);
  if (!exports.empty()) out += (out.empty() ? "" : ", ") + exports;
  return out;
}

}  // namespace magcal::report
