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

}  // namespace magcal::programs
