#include "field.hpp"

#include <cmath>

namespace magcal::hil {
namespace {

// 0.5 G, about Europe's total field, dipping 60 degrees: inside both chips' default ranges.
constexpr Gauss3 kEarthGauss = {0.25, 0.0, -0.433};
// One turn in 4 s: at 200 Hz a step of 0.45 degrees, still several counts on every axis.
constexpr double kTurnRateRadPerS = 2 * M_PI / 4.0;
// Unit rotation axis, tilted so all three axes change.
constexpr Gauss3 kAxis = {0.48, 0.6, 0.64};

}  // namespace

Gauss3 field_at(std::uint64_t t_us) {
  // The sensor turns by +angle, so it sees the field turned by -angle (Rodrigues' formula).
  const double angle = -kTurnRateRadPerS * static_cast<double>(t_us) * 1e-6;
  const double c = std::cos(angle), s = std::sin(angle);
  const Gauss3& v = kEarthGauss;
  const Gauss3& k = kAxis;
  const double dot = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
  const Gauss3 cross = {k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2],
                        k[0] * v[1] - k[1] * v[0]};
  Gauss3 out;
  for (std::size_t i = 0; i < 3; ++i) out[i] = v[i] * c + cross[i] * s + k[i] * dot * (1 - c);
  return out;
}

}  // namespace magcal::hil
