#include "counts_gain.hpp"

#include <cstdio>

#include "magcal/protocol/command.hpp"

namespace magcal::daemon {

std::optional<CountsGain> counts_gain(const std::string& units, const std::string& chip,
                                      const std::optional<std::uint8_t>& gain_code) {
  if (units != "counts" || !gain_code) return std::nullopt;
  const auto parsed = protocol::parse_chip(chip);
  if (!parsed || !protocol::lsb_per_gauss(*parsed, *gain_code)) return std::nullopt;
  return CountsGain{*parsed, *gain_code};
}

std::optional<CountsGain> result_counts_gain(const nlohmann::json& result) {
  if (!result.is_object()) return std::nullopt;
  const auto text = [&](const char* key) {
    const auto it = result.find(key);
    return it != result.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  const auto code = result.find("gain_code");
  // A whole number 0..255 (the frames' one byte), however the JSON holds it.
  if (code == result.end() || !code->is_number_integer() || code->get<std::int64_t>() < 0 ||
      code->get<std::int64_t>() > 255)
    return std::nullopt;
  return counts_gain(text("units"), text("chip"),
                     static_cast<std::uint8_t>(code->get<std::int64_t>()));
}

namespace {

double lsb_of(const CountsGain& gain) {
  return protocol::lsb_per_gauss(gain.chip, gain.gain_code).value_or(0);
}

// "gain code 5 (±4.7 Ga, 390 LSB/G)", the chip named when `with_chip`.
std::string words(const CountsGain& gain, bool with_chip) {
  char text[96];
  std::snprintf(text, sizeof text, "gain code %u%s%s (±%g Ga, %g LSB/G)", unsigned{gain.gain_code},
                with_chip ? " of the " : "", with_chip ? protocol::to_string(gain.chip) : "",
                protocol::range_gauss(gain.chip, gain.gain_code).value_or(0), lsb_of(gain));
  return text;
}

}  // namespace

std::string gain_words(const CountsGain& gain) {
  return words(gain, true);
}

std::optional<std::string> counts_gain_mismatch(const std::optional<CountsGain>& calibration,
                                                const std::optional<CountsGain>& samples,
                                                const std::string& samples_name) {
  if (!calibration || !samples || lsb_of(*calibration) == lsb_of(*samples)) return std::nullopt;
  char ratio[32];
  std::snprintf(ratio, sizeof ratio, "%.3g", lsb_of(*samples) / lsb_of(*calibration));
  return "fitted in counts at " + gain_words(*calibration) + " and " + samples_name + " are at " +
         words(*samples, samples->chip != calibration->chip) +
         ": a count is a field only at its gain, and the same field reads " + ratio +
         " times the counts at the samples' gain";
}

}  // namespace magcal::daemon
