// The Wire library hangs forever on a stuck bus unless its timeout is on (it is off by default
// in the AVR core), and after a timeout a slave may still hold SDA low mid-byte. Recovery is the
// usual one (NXP UM10204, "bus clear"): clock SCL up to nine times until the slave lets SDA go,
// then a STOP.
#include "i2c_bus.h"

#include <Arduino.h>
#include <Wire.h>

namespace bridge {
namespace {

const uint32_t kClockHz = 400000;
// A whole 7-byte read at 400 kHz takes ~0.25 ms; 5 ms means the bus is stuck, not slow.
const uint32_t kWireTimeoutUs = 5000;
// Tries per transaction: a glitch costs a retry, not a measurement.
const uint8_t kAttempts = 3;
const uint8_t kClearClocks = 9;  // one byte plus its ACK bit: the most a slave can still owe
const uint8_t kHalfClockUs = 5;  // 100 kHz while bit-banging

uint16_t g_recoveries = 0;

void start_wire() {
  Wire.begin();
  Wire.setClock(kClockHz);
  Wire.setWireTimeout(kWireTimeoutUs, true);  // true: reset the TWI hardware on a timeout
}

// Lines are released by making the pin an input with its pull-up and pulled low by driving 0,
// as an open-drain bus must be.
void release(uint8_t pin) {
  pinMode(pin, INPUT_PULLUP);
}
void pull_low(uint8_t pin) {
  digitalWrite(pin, LOW);
  pinMode(pin, OUTPUT);
}

void recover_bus() {
  ++g_recoveries;
  Wire.end();
  release(SDA);
  release(SCL);
  delayMicroseconds(kHalfClockUs);
  for (uint8_t i = 0; i < kClearClocks && digitalRead(SDA) == LOW; ++i) {
    pull_low(SCL);
    delayMicroseconds(kHalfClockUs);
    release(SCL);
    delayMicroseconds(kHalfClockUs);
  }
  // STOP: SDA rises while SCL is high.
  pull_low(SDA);
  delayMicroseconds(kHalfClockUs);
  release(SCL);
  delayMicroseconds(kHalfClockUs);
  release(SDA);
  delayMicroseconds(kHalfClockUs);
  start_wire();
  Wire.clearWireTimeoutFlag();
}

// After a failed attempt: recover the bus if the failure was a timeout.
void after_failure() {
  if (Wire.getWireTimeoutFlag()) recover_bus();
}

bool write_once(uint8_t address, uint8_t reg, uint8_t value) {
  Wire.beginTransmission(address);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

bool read_once(uint8_t address, uint8_t reg, uint8_t* out, uint8_t count) {
  Wire.beginTransmission(address);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return false;  // repeated start: no STOP in between
  if (Wire.requestFrom(address, count) != count) return false;
  for (uint8_t i = 0; i < count; ++i) out[i] = static_cast<uint8_t>(Wire.read());
  return true;
}

}  // namespace

void i2c_begin() {
  start_wire();
}

bool i2c_write(uint8_t address, uint8_t reg, uint8_t value) {
  for (uint8_t attempt = 0; attempt < kAttempts; ++attempt) {
    if (write_once(address, reg, value)) return true;
    after_failure();
  }
  return false;
}

bool i2c_read(uint8_t address, uint8_t reg, uint8_t* out, uint8_t count) {
  for (uint8_t attempt = 0; attempt < kAttempts; ++attempt) {
    if (read_once(address, reg, out, count)) return true;
    while (Wire.available() > 0) Wire.read();  // a short read leaves bytes behind
    after_failure();
  }
  return false;
}

uint16_t i2c_recoveries() {
  return g_recoveries;
}

}  // namespace bridge
