// Names of formats, chips and units; the datasheet gain tables; make_decoder().
#include <array>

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

const char* to_string(Units units) {
  return units == Units::microtesla ? "ut" : "counts";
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

std::optional<Units> parse_units(const std::string& text) {
  if (text == "counts") return Units::counts;
  if (text == "ut" || text == "uT" || text == "microtesla") return Units::microtesla;
  return std::nullopt;
}

std::optional<double> lsb_per_gauss(Chip chip, std::uint8_t gain_code) {
  // HMC5883L datasheet, Configuration Register B, "Gain Settings" table (LSB/Gauss).
  static constexpr std::array<double, 8> kHmc5883lLsbPerGauss = {1370, 1090, 820, 660,
                                                                 440,  390,  330, 230};
  // QMC5883L datasheet, control register 2 RNG: 2 G -> 12000 LSB/G, 8 G -> 3000 LSB/G.
  static constexpr std::array<double, 2> kQmc5883lLsbPerGauss = {12000, 3000};
  if (chip == Chip::hmc5883l) {
    if (gain_code < kHmc5883lLsbPerGauss.size()) return kHmc5883lLsbPerGauss[gain_code];
    return std::nullopt;
  }
  if (gain_code < kQmc5883lLsbPerGauss.size()) return kQmc5883lLsbPerGauss[gain_code];
  return std::nullopt;
}

std::uint8_t chip_id(Chip chip) {
  return chip == Chip::qmc5883l ? MAGCAL_CHIP_QMC5883L : MAGCAL_CHIP_HMC5883L;
}

}  // namespace magcal::protocol
