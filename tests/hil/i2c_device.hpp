// What a chip model on the simulated I2C bus answers to. The rig calls these as the ATmega's
// TWI master moves through a transaction; a model never sees another chip's traffic.
#pragma once

#include <cstdint>

namespace magcal::hil {

class I2cDevice {
 public:
  virtual ~I2cDevice() = default;
  virtual std::uint8_t address() const = 0;  // 7-bit
  // A START (or repeated START) addressed to us; false = NACK (the master sees an error).
  virtual bool start(bool read) = 0;
  // A byte written by the master; false = NACK.
  virtual bool write(std::uint8_t byte) = 0;
  // The next byte the master reads.
  virtual std::uint8_t read() = 0;
  // STOP: the transaction is over.
  virtual void stop() = 0;
};

}  // namespace magcal::hil
