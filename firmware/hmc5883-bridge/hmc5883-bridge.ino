// hmc5883-bridge: reads an HMC5883L over I2C and sends magcal `binary` frames over USB serial
// (protocol/FORMAT.md). The frame encoder is protocol/include/magcal/protocol/frame.h, the same
// header the host's simulator and tests use; see README.md for how the build finds it.
//
// Register values are from the HMC5883L datasheet (Honeywell, 3-Axis Digital Compass IC).
#include <Wire.h>

#if __has_include("frame.h")
#include "frame.h"  // copied next to the sketch
#else
#include <magcal/protocol/frame.h>  // -I<repo>/protocol/include
#endif

namespace {

const uint8_t kHmcAddress = 0x1E;  // 7-bit I2C address

// Registers.
const uint8_t kRegConfigA = 0x00;
const uint8_t kRegConfigB = 0x01;
const uint8_t kRegMode = 0x02;
const uint8_t kRegDataXMsb = 0x03;  // X MSB, X LSB, Z MSB, Z LSB, Y MSB, Y LSB
const uint8_t kRegStatus = 0x09;    // bit 0 RDY: new data in all six data registers
const uint8_t kRegIdA = 0x0A;       // identification: 'H', '4', '3'

// CRA = 0x78: MA = 11 (average 8 samples per output), DO = 110 (75 Hz output), MS = 00 (normal
// measurement, no bias).
const uint8_t kConfigA = 0x78;
// CRB gain code GN (bits 7..5): 1 = +-1.3 Ga, 1090 LSB/gauss, the chip's default. Earth's field
// (0.25-0.65 G) stays well inside its range; the code travels in every frame.
const uint8_t kGainCode = 1;
// Mode register 0x00: continuous-measurement mode.
const uint8_t kModeContinuous = 0x00;

const uint32_t kSerialBaud = 115200;  // 75 frames/s * 16 bytes = 1200 B/s, far below the line's
const uint8_t kLedPin = LED_BUILTIN;

uint16_t g_sequence = 0;

bool write_register(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(kHmcAddress);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

// Reads `count` consecutive registers from `reg` (the chip auto-increments its pointer).
bool read_registers(uint8_t reg, uint8_t* out, uint8_t count) {
  Wire.beginTransmission(kHmcAddress);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return false;
  if (Wire.requestFrom(kHmcAddress, count) != count) return false;
  for (uint8_t i = 0; i < count; ++i) out[i] = static_cast<uint8_t>(Wire.read());
  return true;
}

bool configure() {
  uint8_t id[3];
  if (!read_registers(kRegIdA, id, 3) || id[0] != 'H' || id[1] != '4' || id[2] != '3') {
    return false;  // not an HMC5883L (a QMC5883L answers at 0x0D instead)
  }
  return write_register(kRegConfigA, kConfigA) &&
         write_register(kRegConfigB, static_cast<uint8_t>(kGainCode << 5)) &&
         write_register(kRegMode, kModeContinuous);
}

}  // namespace

void setup() {
  pinMode(kLedPin, OUTPUT);
  Serial.begin(kSerialBaud);
  Wire.begin();
  Wire.setClock(400000);  // the HMC5883L supports 400 kHz fast mode
  // Keep trying until the chip answers: blink while it does not.
  while (!configure()) {
    digitalWrite(kLedPin, !digitalRead(kLedPin));
    delay(250);
  }
  digitalWrite(kLedPin, LOW);
  delay(7);  // the first measurement is ready ~6 ms after entering continuous mode
}

void loop() {
  uint8_t status = 0;
  if (!read_registers(kRegStatus, &status, 1) || (status & 0x01u) == 0) return;  // not ready
  uint8_t registers[6];
  if (!read_registers(kRegDataXMsb, registers, sizeof registers)) {
    // A failed I2C read loses this reading: the sequence still advances, so the host counts
    // it as a gap.
    ++g_sequence;
    return;
  }
  uint8_t frame[MAGCAL_FRAME_SIZE];
  magcal_frame_encode(frame, g_sequence++, MAGCAL_CHIP_HMC5883L, kGainCode, registers);
  Serial.write(frame, sizeof frame);
}
