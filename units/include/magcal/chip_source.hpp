// Where a session's chip name came from, kept once for all who write or read it: magcald's
// session.json and /status ("chip_source"), the "# chip:" line of GET /samples that input/ reads
// back for `magcal fit`, the result JSON and the autopilot exports' comment (report/). Header
// only and standard C++ only, like units.hpp.
#pragma once

#include <optional>
#include <string_view>

#include "magcal/enum_names.hpp"

namespace magcal {

// In order of trust: a file whose lines name one chip from two sources is as good as the later.
enum class ChipSource {
  device,      // the device identified it (identify's answer, a binary frame's chip id)
  configured,  // the operator named it: magcald's --chip, or `chip =` in its config file
  fallback,    // nothing named it: magcald's default --chip, a guess
};

// The spellings of session.json, /status and the result JSON; "# chip: NAME (configured)" and
// "(default)" on the samples' comment line.
inline constexpr EnumName<ChipSource> kChipSourceNames[] = {
    {ChipSource::device, "device"},
    {ChipSource::configured, "configured"},
    {ChipSource::fallback, "default"},
};

inline const char* to_string(ChipSource source) {
  return name_of(kChipSourceNames, source, "unknown");
}
inline std::optional<ChipSource> parse_chip_source(std::string_view text) {
  return parse_name(kChipSourceNames, text);
}

// True when a frame taken from the chip is a guess: nobody said which chip it is.
constexpr bool chip_is_guess(ChipSource source) {
  return source == ChipSource::fallback;
}

}  // namespace magcal
