// The field the chip models measure: a constant Earth-like field vector in the rig's frame,
// seen by a sensor turning at a constant rate about a tilted axis, so every measurement time
// gives a different, known reading.
#pragma once

#include <array>
#include <cstdint>

namespace magcal::hil {

using Gauss3 = std::array<double, 3>;

// Field in gauss in the sensor's axes at simulated time t_us.
Gauss3 field_at(std::uint64_t t_us);

}  // namespace magcal::hil
