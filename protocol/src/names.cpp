// Names of formats, chips and units; make_decoder(). (The gain tables are in decoder.hpp.)

#include "decoders.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/protocol/frame.h"

namespace magcal::protocol {

std::unique_ptr<Decoder> make_decoder(const DecoderOptions& options) {
  switch (options.format) {
    case Format::binary:
      return detail::make_binary_decoder(options);
    case Format::ascii:
      return detail::make_ascii_decoder(options);
    case Format::motioncal:
      return detail::make_motioncal_decoder(options);
    case Format::automatic:
      break;
  }
  return detail::make_auto_decoder(options);
}

const char* to_string(Format format) {
  switch (format) {
    case Format::binary:
      return "binary";
    case Format::ascii:
      return "ascii";
    case Format::motioncal:
      return "motioncal";
    case Format::automatic:
      break;
  }
  return "auto";
}

const char* to_string(Chip chip) {
  return chip == Chip::qmc5883l ? "qmc5883l" : "hmc5883l";
}

std::optional<Format> parse_format(const std::string& text) {
  if (text == "binary") return Format::binary;
  if (text == "ascii") return Format::ascii;
  if (text == "motioncal") return Format::motioncal;
  if (text == "auto" || text == "automatic") return Format::automatic;
  return std::nullopt;
}

std::optional<Chip> parse_chip(const std::string& text) {
  if (text == "hmc5883l" || text == "hmc5883") return Chip::hmc5883l;
  if (text == "qmc5883l" || text == "qmc5883") return Chip::qmc5883l;
  return std::nullopt;
}

Units output_units(const DecoderOptions& options, Format detected) {
  if (detected == Format::ascii) {
    // An ascii line is converted only between physical units; counts stay counts.
    return conversion_factor(options.text_units, options.units) ? options.units
                                                                : options.text_units;
  }
  if (detected == Format::motioncal && options.units != Units::counts &&
      !is_physical(options.units))
    return Units::counts;
  if (detected == Format::binary && !is_physical(options.units)) return Units::counts;
  return options.units;
}

std::uint8_t chip_id(Chip chip) {
  return chip == Chip::qmc5883l ? MAGCAL_CHIP_QMC5883L : MAGCAL_CHIP_HMC5883L;
}

}  // namespace magcal::protocol
