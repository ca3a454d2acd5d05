// The rig tests' acceptance limits (a magcald.conf [acceptance] section) and how a test reads
// which of its checks failed.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace magcal::testing {

// Healthy: a full-sphere rotation with the simulator's 3.6-count noise gives radius_std < 0.015,
// |center| < 0.01 and coverage > 0.8 (measured; see fit/README.md for the accuracy figures).
constexpr const char* kRigLimits =
    "[acceptance]\n"
    "radius_std_max = 0.04\n"
    "center_max = 0.05\n"
    "radius_min = 0.95\n"
    "radius_max = 1.05\n"
    "coverage_min = 0.6\n"
    "verdicts = good|marginal\n";

// The names of the checks of an acceptance object that did not pass, in its order.
inline std::vector<std::string> failing_checks(const nlohmann::json& acceptance) {
  std::vector<std::string> names;
  for (const nlohmann::json& c : acceptance["checks"])
    if (!c["pass"].get<bool>()) names.push_back(c["name"]);
  return names;
}

}  // namespace magcal::testing
