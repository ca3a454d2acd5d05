// ChipModel: what both magnetometer models share — the log of every measurement the chip
// produced (the truth a test compares magcald's samples with) and the faults a test injects
// (NACKed transactions, a stretch of overflowing field).
#pragma once

#include <cstdint>
#include <vector>

#include "i2c_device.hpp"

namespace magcal::hil {

// One result the chip put in its data registers.
struct Measurement {
  std::uint64_t t_us = 0;            // simulated time it was placed
  std::int16_t x = 0, y = 0, z = 0;  // counts, as a decoder reads them from the registers
  bool overflow = false;             // the chip flagged it (HMC -4096, QMC OVL + saturation)
  bool read = false;                 // the master read all six data registers of it at least once
  // A reading of the field, for a frame. False for what a bridge must read and throw away: an
  // HMC5883L self-test (bias) measurement, or the first one after a gain write (datasheet: it
  // keeps the previous gain).
  bool for_frame = true;
  std::uint8_t gain_code = 0;  // the gain it was made at
};

class ChipModel : public I2cDevice {
 public:
  // The next `count` START conditions addressed to the chip are NACKed (a glitch).
  void nack_next(unsigned count) { nacks_left_ += count; }
  // Every START in [from_us, to_us) is NACKed (the chip browns out or a wire is loose).
  void nack_between(std::uint64_t from_us, std::uint64_t to_us) {
    outage_from_us_ = from_us;
    outage_to_us_ = to_us;
  }
  // Measurements placed in [from_us, to_us) see ten times the field: every axis overflows.
  void overflow_between(std::uint64_t from_us, std::uint64_t to_us) {
    overflow_from_us_ = from_us;
    overflow_to_us_ = to_us;
  }

  // Ends the scenario: from now on the chip NACKs everything and its results are not logged,
  // so the frames still in the bridge's UART can drain without new ones following.
  void freeze() { frozen_ = true; }

  const std::vector<Measurement>& measurements() const { return measurements_; }
  unsigned nacks_given() const { return nacks_given_; }

  bool start(bool read) final;

 protected:
  // now_us: the simulated time, for the outage window.
  virtual std::uint64_t now_us() const = 0;
  virtual void begin(bool read) = 0;
  bool frozen() const { return frozen_; }
  double field_scale(std::uint64_t t_us) const {
    return t_us >= overflow_from_us_ && t_us < overflow_to_us_ ? 10.0 : 1.0;
  }

  std::vector<Measurement> measurements_;

 private:
  bool frozen_ = false;
  unsigned nacks_left_ = 0;
  unsigned nacks_given_ = 0;
  std::uint64_t outage_from_us_ = 0, outage_to_us_ = 0;
  std::uint64_t overflow_from_us_ = 0, overflow_to_us_ = 0;
};

}  // namespace magcal::hil
