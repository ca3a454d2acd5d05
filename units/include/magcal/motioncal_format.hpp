// PJRC MotionCal's serial format, kept once for both of its readers: protocol/'s motioncal
// decoder (a bridge's stream) and input/'s sample-file reader (a saved capture). Header only and
// standard C++ only, like units.hpp, so both use it and still do not depend on each other.
#pragma once

#include <array>
#include <cstddef>
#include <string_view>

namespace magcal {

// "Raw:ax,ay,az,gx,gy,gz,mx,my,mz", nine integers. MotionCal reads them with imuread.h's
// G_PER_COUNT (1/8192 g), DEG_PER_SEC_PER_COUNT (1/16 deg/s) and UT_PER_COUNT (0.1 uT), which
// the MotionCal-compatible sketches (PJRC, Adafruit) match by printing int(uT * 10).
inline constexpr std::size_t kMotionCalRawFields = 9;
// The magnetometer is the last three fields: mx is field 7, index 6.
inline constexpr std::size_t kMotionCalRawFirstMagnetometerField = 6;
// Counts per uT of the magnetometer fields (UT_PER_COUNT = 0.1). Divide by it rather than
// multiply by 0.1: -51 / 10 is the double nearest -5.1, -51 * 0.1 is not.
inline constexpr double kMotionCalRawPerMicrotesla = 10.0;
// The stream's other records, with their tags' ':', which carry no new sample: the sketches'
// "Uni:" lines (the Raw: readings in SI floats) and the "Cal1:", "Cal2:" lines MotionCal echoes.
// Some hold three numbers after the tag, so the ascii grammar alone would take them.
inline constexpr std::array<std::string_view, 3> kMotionCalOtherRecords = {
    "Uni:", "Cal1:", "Cal2:"};

}  // namespace magcal
