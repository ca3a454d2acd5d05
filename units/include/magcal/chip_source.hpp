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
  unrecorded,  // configured or the default: an older magcald wrote "configured" for both
  fallback,    // nothing named it: magcald's default --chip, a guess
};

// The spellings of session.json, /status and the result JSON; "# chip: NAME (configured)" and
// "(default)" on the samples' comment line.
inline constexpr EnumName<ChipSource> kChipSourceNames[] = {
    {ChipSource::device, "device"},
    {ChipSource::configured, "configured"},
    {ChipSource::unrecorded, "unrecorded"},
    {ChipSource::fallback, "default"},
};

inline const char* to_string(ChipSource source) {
  return name_of(kChipSourceNames, source, "unknown");
}
inline std::optional<ChipSource> parse_chip_source(std::string_view text) {
  return parse_name(kChipSourceNames, text);
}

// True when a frame taken from the chip may be a guess: nobody may have said which chip it is.
constexpr bool chip_is_guess(ChipSource source) {
  return source == ChipSource::fallback || source == ChipSource::unrecorded;
}

// Who named a chip, as a saved record says: `text` its "chip_source" (empty when it has none),
// `three_way` whether its writer told the default from --chip. Before that, "configured" was
// written for the default too, and before that nothing at all.
inline ChipSource recorded_chip_source(std::string_view text, bool three_way) {
  const std::optional<ChipSource> said = parse_chip_source(text);
  if (said && (three_way || *said != ChipSource::configured)) return *said;
  return ChipSource::unrecorded;
}

}  // namespace magcal
