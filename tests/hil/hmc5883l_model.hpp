// Hmc5883lModel: the HMC5883L as its datasheet describes it (Honeywell, "3-Axis Digital
// Compass IC HMC5883L", rev. E), on simavr's clock.
//   registers   0x00 CRA, 0x01 CRB, 0x02 mode, 0x03..0x08 data X, Z, Y (big-endian),
//               0x09 status (RDY bit 0, LOCK bit 1), 0x0A..0x0C "H43"
//   pointer     the first byte written sets it; it advances after each byte read or written,
//               from 0x08 back to 0x03 (so data can be read over and over) and from 0x0C to 0x00
//   single      mode 01 starts one measurement; 6 ms later the result is placed and the chip
//               idles (mode reads 11)
//   RDY         not cleared by reading the data: low only for the 250 us before a result is
//               placed
//   LOCK        set once some but not all six data registers were read, or the mode register
//               was read; cleared by reading all six, writing the mode or CRA. A result due
//               while locked is not placed (lost).
//   overflow    an axis outside the 12-bit ADC range (-2048..2047) reads -4096
//   gain        the first measurement started after a CRB write keeps the previous gain
//               (datasheet, Configuration Register B); it is logged with for_frame = false
//   self-test   CRA MS = 01 / 10: the result is the bias field alone (the chip subtracts the
//               ambient field), +-1.16 Ga on X and Y, +-1.08 Ga on Z (datasheet, "Self Test
//               Operation"); logged with for_frame = false
// Continuous mode is not modelled; entering it is counted in unsupported_modes().
#pragma once

#include <array>
#include <cstdint>

#include "chip_model.hpp"

struct avr_t;

namespace magcal::hil {

class Hmc5883lModel final : public ChipModel {
 public:
  explicit Hmc5883lModel(avr_t* avr);
  std::uint8_t address() const override { return 0x1E; }
  bool write(std::uint8_t byte) override;
  std::uint8_t read() override;
  void stop() override;

  unsigned triggers() const { return triggers_; }
  unsigned lost_to_lock() const { return lost_to_lock_; }
  unsigned unsupported_modes() const { return unsupported_modes_; }
  // A broken axis (0 = X, 1 = Y, 2 = Z): it reads `counts` whatever the field or bias, as an
  // axis whose bridge or strap is dead does.
  void break_axis(unsigned axis, std::int16_t counts) {
    broken_axis_ = static_cast<int>(axis);
    broken_counts_ = counts;
  }
  // The counts the last self-test measurements gave (positive and negative bias), x, y, z.
  const std::array<std::int16_t, 3>& last_positive_bias() const { return last_bias_[0]; }
  const std::array<std::int16_t, 3>& last_negative_bias() const { return last_bias_[1]; }

 protected:
  std::uint64_t now_us() const override;
  void begin(bool read) override;

 private:
  static std::uint64_t on_rdy_low(avr_t* avr, std::uint64_t when, void* param);
  static std::uint64_t on_result(avr_t* avr, std::uint64_t when, void* param);
  void write_register(std::uint8_t reg, std::uint8_t value);
  void place_result();

  avr_t* avr_;
  std::array<std::uint8_t, 13> reg_{};
  std::uint8_t pointer_ = 0;
  bool pointer_pending_ = false;  // a write transaction's first byte is the pointer
  bool ready_ = false;
  bool lock_ = false;
  std::uint8_t data_read_mask_ = 0;  // which of the six data registers were read (bit = reg - 3)
  bool measuring_ = false;
  bool current_counted_ = false;     // the placed result's `read` is already set
  std::uint8_t effective_gain_ = 1;  // the gain measurements are made at (CRB's power-on GN)
  bool gain_written_ = false;        // CRB written since the last measurement started
  std::uint8_t measuring_gain_ = 1;  // the running measurement's gain
  bool measuring_settles_ = false;   // the running measurement is the first after a gain write
  int broken_axis_ = -1;
  std::int16_t broken_counts_ = 0;
  std::array<std::array<std::int16_t, 3>, 2> last_bias_{};
  unsigned triggers_ = 0, lost_to_lock_ = 0, unsupported_modes_ = 0;
};

}  // namespace magcal::hil
