// Names of formats, chips and units; make_decoder(); a bad line's reason in words. (The gain
// tables are in decoder.hpp.)
#include <cstdio>
#include <string>

#include "decoders.hpp"
#include "magcal/enum_names.hpp"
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

// One table per enum; the first spelling of a value is the printed one (enum_names.hpp).
constexpr EnumName<Format> kFormatNames[] = {{Format::binary, "binary"},
                                             {Format::ascii, "ascii"},
                                             {Format::motioncal, "motioncal"},
                                             {Format::automatic, "auto"},
                                             {Format::automatic, "automatic"}};
constexpr EnumName<Chip> kChipNames[] = {{Chip::hmc5883l, "hmc5883l"},
                                         {Chip::qmc5883l, "qmc5883l"},
                                         {Chip::hmc5883l, "hmc5883"},
                                         {Chip::qmc5883l, "qmc5883"}};

std::string format_names(std::initializer_list<Format> except) {
  return spellings(kFormatNames, except);
}

std::string chip_names() {
  return spellings(kChipNames);
}

const char* to_string(Format format) {
  return name_of(kFormatNames, format, "auto");
}

const char* to_string(Chip chip) {
  return name_of(kChipNames, chip, "hmc5883l");
}

std::optional<Format> parse_format(const std::string& text) {
  return parse_name(kFormatNames, text);
}

std::optional<Chip> parse_chip(const std::string& text) {
  return parse_name_any_case(kChipNames, text);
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

const char* units_option(Format detected) {
  return detected == Format::ascii ? "--input-units" : "--units";
}

std::optional<std::string> units_refusal(const DecoderOptions& options, Format detected) {
  if (detected == Format::motioncal && options.units == Units::counts)
    return std::string(
        "--units counts: MotionCal Raw: lines carry 0.1 uT, not register counts; give uT, "
        "gauss or mG (default uT)");
  return std::nullopt;
}

std::uint8_t chip_id(Chip chip) {
  return chip == Chip::qmc5883l ? MAGCAL_CHIP_QMC5883L : MAGCAL_CHIP_HMC5883L;
}

std::string describe(const BadLine& bad) {
  std::string why;
  switch (bad.reason) {
    case BadLineReason::no_number:
      why = "no number on it (a header or a message)";
      break;
    case BadLineReason::number_count:
      why = std::to_string(bad.numbers) + " numbers, where a line holds 3 (x, y, z)";
      break;
    case BadLineReason::grammar:
      why =
          "3 numbers, not as protocol/FORMAT.md's ascii lines write them (labels x, y, z once "
          "each or none, unit words only after them)";
      break;
    case BadLineReason::not_motioncal:
      why = "not a MotionCal line (Raw: and nine integers, or Uni:, Cal1:, Cal2:)";
      break;
    case BadLineReason::non_text_byte: {
      char hex[8];
      std::snprintf(hex, sizeof hex, "0x%02x", bad.byte);
      why = std::string("a byte ") + hex + " outside printable ASCII (noise, or a binary stream)";
      break;
    }
    case BadLineReason::overlong:
      why = "longer than " + std::to_string(kMaxLineBytes) + " bytes";
      break;
    case BadLineReason::not_finite:
      why = "a value that is not finite in the output unit";
      break;
  }
  return "line " + std::to_string(bad.line) + ": " + why;
}

}  // namespace magcal::protocol
