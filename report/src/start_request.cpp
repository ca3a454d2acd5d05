#include "magcal/report/start_request.hpp"

#include <cmath>

namespace magcal::report {

namespace {

// Well-formed UTF-8 as RFC 3629 defines it (no overlong forms, no surrogates, nothing past
// U+10FFFF): what a JSON text may carry, so a label from a command line cannot fail its encoding.
bool is_utf8(std::string_view text) {
  std::size_t i = 0;
  while (i < text.size()) {
    const auto lead = static_cast<unsigned char>(text[i]);
    std::size_t more = 0;
    unsigned char low = 0x80;  // the second byte's range, narrowed where the lead byte asks
    unsigned char high = 0xBF;
    if (lead < 0x80) {
      more = 0;
    } else if (lead >= 0xC2 && lead <= 0xDF) {
      more = 1;
    } else if (lead >= 0xE0 && lead <= 0xEF) {
      more = 2;
      if (lead == 0xE0) low = 0xA0;   // overlong
      if (lead == 0xED) high = 0x9F;  // surrogates
    } else if (lead >= 0xF0 && lead <= 0xF4) {
      more = 3;
      if (lead == 0xF0) low = 0x90;   // overlong
      if (lead == 0xF4) high = 0x8F;  // past U+10FFFF
    } else {
      return false;
    }
    if (more > text.size() - i - 1) return false;  // cut short
    for (std::size_t k = 1; k <= more; ++k) {
      const auto c = static_cast<unsigned char>(text[i + k]);
      if (c < (k == 1 ? low : 0x80) || c > (k == 1 ? high : 0xBF)) return false;
    }
    i += more + 1;
  }
  return true;
}

}  // namespace

bool valid_label(std::string_view label) {
  return label.size() <= kMaxLabelBytes && is_utf8(label);
}

std::string label_rule() {
  return "a string of at most " + std::to_string(kMaxLabelBytes) + " bytes of well-formed UTF-8";
}

bool valid_auto_stop_coverage(double fraction) {
  return std::isfinite(fraction) && fraction > 0 && fraction <= 1;
}

std::string auto_stop_coverage_rule() {
  return "a fraction in (0, 1]";
}

}  // namespace magcal::report
