// I2cBus: register reads and writes on the Wire bus with retries, a transaction timeout and bus
// recovery. One job: get bytes to and from a chip or say that it could not.
#pragma once

#include <stdint.h>

namespace bridge {

// Starts Wire at 400 kHz (both chips support fast mode) with a transaction timeout.
void i2c_begin();
// Writes one register; true when the chip acknowledged every byte (retried on failure).
bool i2c_write(uint8_t address, uint8_t reg, uint8_t value);
// Reads `count` consecutive registers from `reg` (retried on failure). True only when all
// `count` bytes arrived; `out` is then complete.
bool i2c_read(uint8_t address, uint8_t reg, uint8_t* out, uint8_t count);
// Bus recoveries done so far (a timed-out transaction, then SCL clocked until SDA was free).
uint16_t i2c_recoveries();

}  // namespace bridge
