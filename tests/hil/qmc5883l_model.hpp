// Qmc5883lModel: the QMC5883L as its datasheet describes it (QST, "QMC5883L 3-Axis Magnetic
// Sensor", rev. C), on simavr's clock.
//   registers   0x00..0x05 data X, Y, Z (little-endian), 0x06 status (DRDY bit 0, OVL bit 1,
//               DOR bit 2), 0x07..0x08 temperature, 0x09 CR1 (OSR, RNG, ODR, MODE), 0x0A CR2
//               (SOFT_RST bit 7, ROL_PNT bit 6), 0x0B SET/RESET period, 0x0D chip id 0xFF
//   pointer     advances after each byte; with ROL_PNT it rolls over from 0x06 to 0x00
//   continuous  MODE 01: a result every 1/ODR (10, 50, 100, 200 Hz)
//   DRDY        set when a result is placed, cleared by reading any data register
//   DOR         set when a result is placed while the previous one was not read (that one is
//               lost), cleared by reading the data
//   OVL         an axis out of range: its output saturates at -32768 or 32767
//   SET/RESET   the datasheet asks for 0x01 in 0x0B; set_reset_ok() says whether it was set
//               before measuring began
// A result due while the master is reading is placed at the STOP (the output is double
// buffered), so one transaction never mixes two results.
#pragma once

#include <array>
#include <cstdint>

#include "chip_model.hpp"

struct avr_t;

namespace magcal::hil {

class Qmc5883lModel final : public ChipModel {
 public:
  explicit Qmc5883lModel(avr_t* avr);
  ~Qmc5883lModel() override;
  std::uint8_t address() const override { return 0x0D; }
  bool write(std::uint8_t byte) override;
  std::uint8_t read() override;
  void stop() override;

  unsigned odr_hz() const;
  unsigned lost_to_overrun() const { return lost_to_overrun_; }
  bool set_reset_ok() const { return set_reset_ok_; }

 protected:
  std::uint64_t now_us() const override;
  void begin(bool read) override;

 private:
  static std::uint64_t on_period(avr_t* avr, std::uint64_t when, void* param);
  void write_register(std::uint8_t reg, std::uint8_t value);
  void place_result();
  void start_or_stop_measuring();

  avr_t* avr_;
  std::array<std::uint8_t, 14> reg_{};
  std::uint8_t pointer_ = 0;
  bool pointer_pending_ = false;
  bool in_transaction_ = false;
  bool result_due_ = false;  // a result came during a transaction: place it at the STOP
  bool measuring_ = false;
  bool set_reset_ok_ = false;
  unsigned lost_to_overrun_ = 0;
};

}  // namespace magcal::hil
