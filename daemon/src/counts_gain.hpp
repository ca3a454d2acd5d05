// The gain a calibration in counts holds: K and b in counts are the field only at the gain the
// samples were taken at, so applied to counts of another gain they are off by the gains' ratio
// (HMC5883L gain code 1, 1090 LSB/G, against 5, 390 LSB/G: 0.36). Physical units are converted
// by each frame's own gain and have no gain to compare.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "magcal/protocol/decoder.hpp"

namespace magcal::daemon {

// A chip and one of its gain codes (the frames' `range`, a code the chip's table has).
struct CountsGain {
  protocol::Chip chip;
  std::uint8_t gain_code;
};

// The gain of counts of `chip` (a name as in the session and result JSON) at `gain_code`;
// nullopt when `units` is not "counts" or either is unknown or not the chip's.
std::optional<CountsGain> counts_gain(const std::string& units, const std::string& chip,
                                      const std::optional<std::uint8_t>& gain_code);
// The same from a result JSON's "units", "chip" and "gain_code" (absent in a result stored
// before fits recorded it: unknown).
std::optional<CountsGain> result_counts_gain(const nlohmann::json& result);

// "gain code 1 of the hmc5883l (±1.3 Ga, 1090 LSB/G)".
std::string gain_words(const CountsGain& gain);

// Why a calibration fitted at `calibration` does not apply to counts at `samples` (named
// `samples_name`): both gains and the factor between their counts, "fitted in counts at gain
// code 1 of the hmc5883l (±1.3 Ga, 1090 LSB/G) and the samples of session S are at gain code 5
// (±4.7 Ga, 390 LSB/G): ...". nullopt when the two are of one sensitivity, or either is
// unknown: nothing is known to be wrong.
std::optional<std::string> counts_gain_mismatch(const std::optional<CountsGain>& calibration,
                                                const std::optional<CountsGain>& samples,
                                                const std::string& samples_name);

}  // namespace magcal::daemon
