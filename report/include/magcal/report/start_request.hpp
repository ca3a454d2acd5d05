// What a session's POST /start takes, as facts both sides read: magcald checks the request with
// them, `magcal run` checks its --label and --until-coverage with them where it parses them, so
// a bad value is refused under the option's name before any request is made.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace magcal::report {

// The longest session label, in bytes of UTF-8: it is shown on the page and stored with every
// result, not a place for a document.
inline constexpr std::size_t kMaxLabelBytes = 200;

bool valid_label(std::string_view label);
// What a label must be, completing "label must be ...".
std::string label_rule();

// The longest session duration_s, in seconds: a week, far past any rotation, so a number that is
// not one (milliseconds given as seconds) is refused.
inline constexpr double kMaxSessionDurationS = 7 * 86400;

// A coverage fraction in (0, 1]: 0 would stop at the first sample, above 1 never.
bool valid_auto_stop_coverage(double fraction);
// What an auto-stop coverage must be, completing "auto_stop_coverage must be ...".
std::string auto_stop_coverage_rule();

}  // namespace magcal::report
