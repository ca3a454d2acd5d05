// HMC5883L, from its datasheet (Honeywell, "3-Axis Digital Compass IC HMC5883L").
//
// Why single-measurement mode: the status register's RDY bit is NOT cleared by reading the
// data; it drops only for ~250 us when the chip writes the next result. Polling RDY in
// continuous mode re-reads one sample many times. In single-measurement mode each trigger makes
// exactly one result, written once, and the chip idles until the next trigger, so "one trigger,
// one read" cannot repeat a sample, and a failed read can be retried (the data stays put).
//
// Order at each slot: trigger measurement k+1 first, then read measurement k. The new result is
// written only when its measurement ends (~6 ms later), so reading k after the trigger is safe,
// and k had a whole period (>= 6.25 ms at 160 Hz) to finish; a trigger that came late is
// given its full measurement time before it is read.
//
// Gain: "the very first measurement after a gain change maintains the same gain as the previous
// setting" (datasheet, Configuration Register B), so after every CRB write one measurement is
// made and thrown away before measuring for frames again.
#include "hmc5883l.h"

#include <Arduino.h>

#include "i2c_bus.h"

#if __has_include("command.h")
#include "command.h"
#else
#include <magcal/protocol/command.h>
#endif

namespace bridge {
namespace {

const uint8_t kAddress = 0x1E;  // 7-bit I2C address
const uint8_t kRegConfigA = 0x00;
const uint8_t kRegConfigB = 0x01;
const uint8_t kRegMode = 0x02;
const uint8_t kRegDataXMsb = 0x03;  // X MSB, X LSB, Z MSB, Z LSB, Y MSB, Y LSB
const uint8_t kRegStatus = 0x09;    // bit 0 RDY, bit 1 LOCK
const uint8_t kRegIdA = 0x0A;       // 'H', '4', '3'
const uint8_t kStatusReady = 0x01;

// CRA = 0x10: MA = 00 (1 sample per output: 8-sample averaging would not fit 160 Hz), DO = 100
// (ignored in single mode), MS = 00 (normal measurement, no bias); MS = 01 / 10 bias the
// offset straps positively / negatively for the self-test.
const uint8_t kConfigA = 0x10;
const uint8_t kBiasPositive = 0x01;
const uint8_t kBiasNegative = 0x02;
const uint8_t kModeSingle = 0x01;

// A single measurement takes 6 ms (datasheet), counted from the end of the trigger's write.
// Reading sooner would find the previous result with RDY still set, and send it twice.
const uint32_t kMeasurementUs = 6000;
// How long a measurement made on the spot (settling, self-test) may take to show RDY.
const uint32_t kReadyWithinUs = 20000;

uint8_t g_rate_hz = MAGCAL_BRIDGE_HMC_RATE_HZ;
uint32_t g_period_us = 1000000UL / MAGCAL_BRIDGE_HMC_RATE_HZ;
uint8_t g_gain_code = kHmcDefaultGainCode;

bool g_pending = false;  // a measurement was triggered and is not read yet
uint32_t g_triggered_us = 0;
uint32_t g_next_slot_us = 0;

bool trigger() {
  const bool ok = i2c_write(kAddress, kRegMode, kModeSingle);
  g_triggered_us = micros();  // after the write: never earlier than the chip's start
  return ok;
}

// Waits for the triggered measurement to finish and reads it.
bool read_triggered(uint8_t* registers) {
  while (micros() - g_triggered_us < kMeasurementUs) {
  }
  uint8_t status = 0;
  while (i2c_read(kAddress, kRegStatus, &status, 1) && (status & kStatusReady) == 0) {
    if (micros() - g_triggered_us > kReadyWithinUs) return false;
  }
  return (status & kStatusReady) != 0 && i2c_read(kAddress, kRegDataXMsb, registers, 6);
}

// One measurement on the spot: trigger, wait, read.
bool measure_once(uint8_t* registers) {
  return trigger() && read_triggered(registers);
}

bool write_gain(uint8_t gain_code) {
  uint8_t settle[6];
  return i2c_write(kAddress, kRegConfigB, static_cast<uint8_t>(gain_code << 5)) &&
         measure_once(settle);  // the first one after the write keeps the old gain
}

}  // namespace

uint8_t hmc_rate_hz() {
  return g_rate_hz;
}
uint8_t hmc_gain_code() {
  return g_gain_code;
}

void hmc_defaults() {
  hmc_set_rate(MAGCAL_BRIDGE_HMC_RATE_HZ);
  g_gain_code = kHmcDefaultGainCode;
}

bool hmc_detect(uint32_t) {
  uint8_t id[3];
  if (!i2c_read(kAddress, kRegIdA, id, sizeof id) || id[0] != 'H' || id[1] != '4' || id[2] != '3') {
    return false;
  }
  g_pending = false;
  if (!i2c_write(kAddress, kRegConfigA, kConfigA) || !write_gain(g_gain_code)) return false;
  return hmc_restart(micros());  // after the settling measurement
}

void hmc_flush(Poll& out) {
  if (!g_pending) return;
  g_pending = false;
  if (read_triggered(out.registers)) {
    out.reading = true;
    out.gain_code = g_gain_code;
  } else {
    out.lost = 1;
  }
}

bool hmc_restart(uint32_t now_us) {
  g_pending = trigger();
  g_next_slot_us = now_us + g_period_us;
  return g_pending;
}

bool hmc_set_rate(uint8_t rate_hz) {
  g_rate_hz = rate_hz;
  g_period_us = 1000000UL / rate_hz;
  return true;  // paced by the bridge: nothing to write to the chip
}

bool hmc_set_gain(uint8_t gain_code) {
  if (!write_gain(gain_code)) return false;
  g_gain_code = gain_code;
  return true;
}

bool hmc_self_test(uint8_t* payload) {
  // Datasheet, "Self Test Operation": gain 5, then MS = 01 and MS = 10; the chip subtracts
  // the ambient field itself. The first measurement after each change is thrown away.
  const uint8_t biases[2] = {kBiasPositive, kBiasNegative};
  bool ok = write_gain(MAGCAL_HMC5883L_SELF_TEST_GAIN);
  payload[0] = MAGCAL_HMC5883L_SELF_TEST_GAIN;
  for (uint8_t b = 0; b < 2 && ok; ++b) {
    uint8_t registers[6];
    ok = i2c_write(kAddress, kRegConfigA, static_cast<uint8_t>(kConfigA | biases[b])) &&
         measure_once(registers) && measure_once(registers);
    // Registers X, Z, Y big-endian -> payload x, y, z big-endian.
    uint8_t* out = payload + 1 + 6 * b;
    out[0] = registers[0];
    out[1] = registers[1];
    out[2] = registers[4];
    out[3] = registers[5];
    out[4] = registers[2];
    out[5] = registers[3];
  }
  // Back to normal measurement at the session's gain, whatever happened above.
  const bool restored = i2c_write(kAddress, kRegConfigA, kConfigA) && write_gain(g_gain_code);
  return ok && restored;
}

Poll hmc_poll(uint32_t now_us) {
  Poll poll;
  poll.gain_code = g_gain_code;
  if (static_cast<int32_t>(now_us - g_next_slot_us) < 0) return poll;  // not time yet
  // A trigger that came late (a stuck bus held it up) has not finished yet: wait for it.
  if (g_pending && now_us - g_triggered_us < kMeasurementUs) return poll;
  // Slots that passed without a trigger (the loop was held up) are measurements lost.
  const uint32_t late_slots = (now_us - g_next_slot_us) / g_period_us;
  poll.lost = static_cast<uint8_t>(late_slots > 255 ? 255 : late_slots);
  g_next_slot_us += (late_slots + 1) * g_period_us;

  const bool had_pending = g_pending;
  g_pending = trigger();
  poll.asked = true;
  poll.answered = g_pending;
  if (!had_pending) {  // the last trigger failed: this slot has no measurement
    ++poll.lost;
    return poll;
  }
  uint8_t status = 0;
  if (i2c_read(kAddress, kRegStatus, &status, 1) && (status & kStatusReady) != 0 &&
      i2c_read(kAddress, kRegDataXMsb, poll.registers, sizeof poll.registers)) {
    poll.reading = true;
    poll.answered = true;
  } else {
    ++poll.lost;
  }
  return poll;
}

}  // namespace bridge
