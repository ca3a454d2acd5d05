#include "magcal/report/start_request.hpp"

#include <cmath>

namespace magcal::report {

bool valid_label(std::string_view label) {
  return label.size() <= kMaxLabelBytes;
}

std::string label_rule() {
  return "a string of at most " + std::to_string(kMaxLabelBytes) + " bytes (UTF-8)";
}

bool valid_auto_stop_coverage(double fraction) {
  return std::isfinite(fraction) && fraction > 0 && fraction <= 1;
}

std::string auto_stop_coverage_rule() {
  return "a fraction in (0, 1]";
}

}  // namespace magcal::report
