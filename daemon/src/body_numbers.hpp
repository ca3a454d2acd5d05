// How a request body's counts and codes are read: one rule for every route that takes one.
#pragma once

#include <cmath>

#include <nlohmann/json.hpp>

namespace magcal::daemon {

// A whole number however it is written: JSON has one number type, so 1000, 1000.0 and 1e3 are
// the same count (a script's float arithmetic or a tool's exponent notation gives the latter).
// The range is the caller's, checked on get<double>().
inline bool is_whole_number(const nlohmann::json& value) {
  if (!value.is_number()) return false;
  const double number = value.get<double>();
  return std::isfinite(number) && number == std::floor(number);
}

}  // namespace magcal::daemon
