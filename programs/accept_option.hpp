// `--accept FILE|k=v,...` of `magcal fit` and `magcal verify`: acceptance limits from a file
// (key = value lines; a magcald config's [acceptance] section) or from the argument itself.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "magcal/report/acceptance.hpp"

namespace magcal::programs {

// An existing file is read; otherwise text holding '=' is a list. Throws
// report::AcceptanceError saying which (and why) for anything else, InputError for a file that
// cannot be read or is not a small regular file.
report::AcceptanceLimits read_accept_option(const std::string& text);
// The same, for an option table's setter: throws cli::UsageError with that message, also for
// text that sets no limit (an empty file, a config without [acceptance] keys).
report::AcceptanceLimits accept_argument(const std::string& text);
// accept_argument for a verification: a limit it cannot be judged by (verdicts) is refused in a
// list, rather than passed with no check; a file's applies where it can, as magcald's config.
report::AcceptanceLimits verification_accept_argument(const std::string& text);

// Adds "acceptance" to `result`, names each failing check on stderr ("<tool>: acceptance
// failed: coverage_min: 0.61 < 0.9"); returns whether every check passed.
bool report_acceptance(nlohmann::json& result, const report::AcceptanceLimits& limits,
                       const char* tool);
// The same with the acceptance already evaluated (report::evaluate_verification_acceptance).
bool report_acceptance(nlohmann::json& result, nlohmann::json acceptance, const char* tool);

// report::default_verification_limits() as --accept's list: "radius_std_max=0.1,...".
std::string default_verification_limits_text();

// What failing the default limits says of a verification, and what to do; `magcal verify` and
// `magcal verify --daemon` print it after "magcal verify: <samples>: not verified: ".
std::string default_limits_failed_text();

}  // namespace magcal::programs
