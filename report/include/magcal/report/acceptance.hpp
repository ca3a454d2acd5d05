// Acceptance limits: the pass/fail a test station acts on, judged on a result JSON (a fit's, or
// a verification's). Pure: no I/O. The checks are listed once, in kAcceptanceChecks
// (acceptance.cpp); the config's [acceptance] keys, the "acceptance" request field, `magcal fit
// --accept` and the result's acceptance.checks[].name all use those names.
#pragma once

#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace magcal::report {

// Every limit is optional; an unset limit is not checked. Calibrated values are in units of
// the target field (1 unless fitted with `field`), so 0.02 means 2 % of the field.
struct AcceptanceLimits {
  std::optional<double> radius_std_max;  // verification.radius_std, calibrated units
  std::optional<double> center_max;      // |verification.center|, calibrated units
  // residuals.rms, the calibrated samples' RMS distance from the calibration's sphere (|C| -
  // target), calibrated units: verifications only (a fit's result has no stored calibration).
  std::optional<double> residual_rms_max;
  std::optional<double> radius_min;    // verification.radius, calibrated units
  std::optional<double> radius_max;    // verification.radius, calibrated units
  std::optional<double> coverage_min;  // coverage.fraction, 0..1
  std::optional<double> b_stddev_max;  // largest |calibration.b_stddev[i]|, µT
  std::optional<double> field_ut_min;  // field magnitude the samples show, µT
  std::optional<double> field_ut_max;  // field magnitude the samples show, µT
  // Allowed quality.verdict values (fits only: a verification has no verdict of its own).
  std::optional<std::vector<std::string>> verdicts;

  bool empty() const;
};

// The documents acceptance judges: a fit's result, or a verification of a stored calibration on
// other samples.
enum class AcceptanceDocument { fit, verification };

// Whether the check or limit `name` can be judged on `document`: every limit reads a value both
// documents have, but verdicts (a verification has no verdict of its own; its calibration's was
// judged at the fit).
bool limit_applies_to(const std::string& name, AcceptanceDocument document);

// A bad key or value; the message names it and what was expected.
class AcceptanceError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// Sets one limit from text ("0.02"; verdicts "good|marginal" or "good,marginal"). A limit no
// value could pass (coverage_min above 1) is refused; check_acceptance_limits checks the pairs
// once every limit is set.
void set_acceptance_limit(AcceptanceLimits& limits, const std::string& key,
                          const std::string& value);

// Refuses a lower limit above its upper one (radius_min above radius_max, field_ut_min above
// field_ut_max): no unit could pass both. The parsers below call it; a caller that sets limits
// one by one calls it after the last. Throws AcceptanceError naming both.
void check_acceptance_limits(const AcceptanceLimits& limits);

// Overrides `base` with the keys of a JSON object ({"coverage_min": 0.9, "verdicts": ["good"]});
// a null value clears that limit. Throws AcceptanceError for an unknown key, a bad value or
// limits no unit could pass (the merged ones: a request's radius_min above the config's
// radius_max too).
AcceptanceLimits merge_acceptance_json(AcceptanceLimits base, const nlohmann::json& object);

// "k=v,k=v" (verdicts separated by '|' there). Throws AcceptanceError, also for a key given
// twice.
AcceptanceLimits parse_acceptance_list(const std::string& text);

// `key = value` lines, '#' comments, blank lines; section headers are allowed and only the
// [acceptance] section's keys are read when the text has any section (so a magcald config file
// can be passed as it is). Throws AcceptanceError naming the line, also for a key set twice.
AcceptanceLimits parse_acceptance_text(const std::string& text);

// Refuses limits asked of a `document` that cannot be judged on it (verdicts on a verification):
// AcceptanceError naming the limit and the documents it applies to. For the limits a request or
// a command line gives; a configured limit applies where it can (limits_for).
void check_limits_apply(const AcceptanceLimits& limits, AcceptanceDocument document);

// `limits` without those `document` cannot be judged by: the configured limits of a fit, used
// for a verification.
AcceptanceLimits limits_for(AcceptanceLimits limits, AcceptanceDocument document);

// The limits a verification is judged by beside those given: the calibrated samples' RMS
// distance from the calibration's own sphere, and their spread about their fitted sphere, at
// most HIGH_RESIDUAL's poor level (fit::kResidualPoor, a fraction of the target field). A
// calibration of another unit, or of this one before its hard or soft iron changed, fails them.
AcceptanceLimits default_verification_limits();

// The limits a verification is judged by: default_verification_limits(), each overridden by the
// one `given` sets (magcald's [acceptance] and the request's, or --accept), and every other
// limit given. A station's coverage_min alone leaves the residual checks in place; a default is
// loosened by giving it, never dropped (there is no "unset" spelling in a config or --accept).
AcceptanceLimits verification_limits(const AcceptanceLimits& given);

// The limits as JSON, with the same names (for logs and the docs' example).
nlohmann::json acceptance_limits_json(const AcceptanceLimits& limits);

// {"pass": bool, "checks": [{"name", "value", "limit", "pass"}, ...]} for the set limits, in
// table order: one check per set limit, so limits never pass with no check. A value the result
// cannot give (e.g. µT for a result in counts, a verdict of a verification) is null, fails, and
// the check carries "reason". Never NaN: a non-finite value is null with a reason too.
// A verification with "field_mismatch" fails whatever the limits (none included): a last check
// "field_mismatch" with the ratio furthest from 1, the limit and the message as its reason.
nlohmann::json evaluate_acceptance(const nlohmann::json& result, const AcceptanceLimits& limits);

// A verification's acceptance: evaluate_acceptance by verification_limits(given), each check
// whose limit is a default marked "default": true, and the whole marked "default_limits": true
// when `given` sets none, so a client can tell a station's limits from these. A field mismatch
// is judged by `given` and its own check alone: it says why already, and the residuals then
// measure the unit mix-up.
nlohmann::json evaluate_verification_acceptance(const nlohmann::json& verification,
                                                const AcceptanceLimits& given);

// Whether a verification's acceptance fails a check of the default limits ("default": true):
// the calibration is most likely another unit's (magcal verify's exit 4, with --daemon too).
bool fails_default_limit(const nlohmann::json& acceptance);

// The names of the checks, in table order (docs and usage texts list them from here).
std::vector<std::string> acceptance_check_names();

}  // namespace magcal::report
