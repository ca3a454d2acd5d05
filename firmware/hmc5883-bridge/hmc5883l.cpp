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
#include "hmc5883l.h"

#include <Arduino.h>

#include "i2c_bus.h"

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
// (ignored in single mode), MS = 00 (normal measurement, no bias).
const uint8_t kConfigA = 0x10;
const uint8_t kModeSingle = 0x01;

const uint32_t kPeriodUs = 1000000UL / MAGCAL_BRIDGE_HMC_RATE_HZ;
// A single measurement takes 6 ms (datasheet), counted from the end of the trigger's write.
// Reading sooner would find the previous result with RDY still set, and send it twice.
const uint32_t kMeasurementUs = 6000;

bool g_pending = false;  // a measurement was triggered and is not read yet
uint32_t g_triggered_us = 0;
uint32_t g_next_slot_us = 0;

bool trigger() {
  const bool ok = i2c_write(kAddress, kRegMode, kModeSingle);
  g_triggered_us = micros();  // after the write: never earlier than the chip's start
  return ok;
}

}  // namespace

bool hmc_detect(uint32_t now_us) {
  uint8_t id[3];
  if (!i2c_read(kAddress, kRegIdA, id, sizeof id) || id[0] != 'H' || id[1] != '4' || id[2] != '3') {
    return false;
  }
  if (!i2c_write(kAddress, kRegConfigA, kConfigA) ||
      !i2c_write(kAddress, kRegConfigB, static_cast<uint8_t>(kHmcGainCode << 5))) {
    return false;
  }
  g_pending = trigger();
  g_next_slot_us = now_us + kPeriodUs;
  return g_pending;
}

Poll hmc_poll(uint32_t now_us) {
  Poll poll;
  if (static_cast<int32_t>(now_us - g_next_slot_us) < 0) return poll;  // not time yet
  // A trigger that came late (a stuck bus held it up) has not finished yet: wait for it.
  if (g_pending && now_us - g_triggered_us < kMeasurementUs) return poll;
  // Slots that passed without a trigger (the loop was held up) are measurements lost.
  const uint32_t late_slots = (now_us - g_next_slot_us) / kPeriodUs;
  poll.lost = static_cast<uint8_t>(late_slots > 255 ? 255 : late_slots);
  g_next_slot_us += (late_slots + 1) * kPeriodUs;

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
