// QMC5883L, from its datasheet (QST, "QMC5883L 3-Axis Magnetic Sensor", rev. C).
//
// Status register 0x06: DRDY (bit 0) is set when a new X/Y/Z result is in the data registers
// and cleared by reading them; OVL (bit 1): an axis is out of range and its output saturates;
// DOR (bit 2): a result was overwritten before it was read (data skipped), cleared by reading.
// With ROL_PNT set the read pointer rolls over from 0x06 back to 0x00, so one 7-byte read from
// 0x06 gives the status and then the data it describes, in one transaction: a failed read
// changed nothing in the chip and is simply retried.
#include "qmc5883l.h"

#include "i2c_bus.h"

namespace bridge {
namespace {

const uint8_t kAddress = 0x0D;
const uint8_t kRegStatus = 0x06;  // then, rolled over: X LSB, X MSB, Y LSB, Y MSB, Z LSB, Z MSB
const uint8_t kRegControl1 = 0x09;
const uint8_t kRegControl2 = 0x0A;
const uint8_t kRegSetResetPeriod = 0x0B;
const uint8_t kRegChipId = 0x0D;
const uint8_t kChipId = 0xFF;
const uint8_t kStatusDataReady = 0x01;
const uint8_t kStatusDataSkipped = 0x04;  // DOR, bit 2
const uint8_t kControl2RollOver = 0x40;   // ROL_PNT
// The datasheet asks for SET/RESET period FBR = 0x01.
const uint8_t kSetResetPeriod = 0x01;

uint8_t g_rate_hz = MAGCAL_BRIDGE_QMC_ODR_HZ;
uint8_t g_gain_code = kQmcDefaultGainCode;

uint8_t odr_code() {
  switch (g_rate_hz) {
    case 10:
      return 0;
    case 50:
      return 1;
    case 100:
      return 2;
    default:
      return 3;  // 200 Hz
  }
}

// CR1: OSR = 00 (512, the least noise), RNG, ODR, MODE = 01 (continuous).
uint8_t control1() {
  return static_cast<uint8_t>((g_gain_code << 4) | (odr_code() << 2) | 0x01);
}

uint32_t g_period_us = 1000000UL / MAGCAL_BRIDGE_QMC_ODR_HZ;
const uint32_t kPollEveryUs = 1000;  // >= 5 polls per period even at 200 Hz

uint32_t g_last_poll_us = 0;
bool g_last_poll_ok = false;
// The last "fresh" result: read at the first poll after it was placed (the previous poll
// answered and DOR was clear), so its read time is its placing time within one poll interval.
bool g_have_fresh = false;
uint32_t g_fresh_us = 0;
uint8_t g_read_since_fresh = 0;  // results read after it
// A result read with DOR set: some were lost before it, how many is known only at the next
// fresh result (the count of periods between two fresh results is exact).
bool g_have_held = false;
uint8_t g_held[6];

uint8_t clamp(uint32_t n) {
  return static_cast<uint8_t>(n > 255 ? 255 : n);
}

const uint8_t kControl2SoftReset = 0x80;  // SOFT_RST, bit 7

}  // namespace

uint8_t qmc_rate_hz() {
  return g_rate_hz;
}
uint8_t qmc_gain_code() {
  return g_gain_code;
}

void qmc_defaults() {
  g_rate_hz = MAGCAL_BRIDGE_QMC_ODR_HZ;
  g_period_us = 1000000UL / g_rate_hz;
  g_gain_code = kQmcDefaultGainCode;
}

bool qmc_soft_reset() {
  return i2c_write(kAddress, kRegControl2, kControl2SoftReset);
}

bool qmc_detect(uint32_t now_us) {
  uint8_t id = 0;
  if (!i2c_read(kAddress, kRegChipId, &id, 1) || id != kChipId) return false;
  if (!i2c_write(kAddress, kRegSetResetPeriod, kSetResetPeriod) ||
      !i2c_write(kAddress, kRegControl2, kControl2RollOver) ||
      !i2c_write(kAddress, kRegControl1, control1())) {
    return false;
  }
  return qmc_restart(now_us);
}

bool qmc_restart(uint32_t now_us) {
  g_last_poll_us = now_us;
  g_last_poll_ok = false;
  g_have_fresh = false;
  g_have_held = false;
  return true;
}

void qmc_flush(Poll& out) {
  // A result held back (DOR) and one placed but not read yet both go out now, at the gain they
  // were made with; the loss count before the held one is unknown here and taken as none.
  out.gain_code = g_gain_code;
  if (g_have_held) {
    for (uint8_t i = 0; i < 6; ++i) out.earlier_registers[i] = g_held[i];
    out.earlier = true;
    g_have_held = false;
  }
  uint8_t bytes[7];
  if (i2c_read(kAddress, kRegStatus, bytes, sizeof bytes) && (bytes[0] & kStatusDataReady) != 0) {
    for (uint8_t i = 0; i < 6; ++i) out.registers[i] = bytes[1 + i];
    out.reading = true;
  }
}

bool qmc_set_rate(uint8_t rate_hz) {
  g_rate_hz = rate_hz;
  g_period_us = 1000000UL / rate_hz;
  return i2c_write(kAddress, kRegControl1, control1());
}

bool qmc_set_gain(uint8_t gain_code) {
  g_gain_code = gain_code;
  return i2c_write(kAddress, kRegControl1, control1());
}

Poll qmc_poll(uint32_t now_us) {
  Poll poll;
  poll.gain_code = g_gain_code;
  if (now_us - g_last_poll_us < kPollEveryUs) return poll;
  g_last_poll_us = now_us;
  uint8_t bytes[7];
  poll.asked = true;
  if (!i2c_read(kAddress, kRegStatus, bytes, sizeof bytes)) {
    g_last_poll_ok = false;
    return poll;
  }
  poll.answered = true;
  const uint8_t status = bytes[0];
  const bool previous_ok = g_last_poll_ok;
  g_last_poll_ok = true;
  if ((status & kStatusDataReady) == 0) return poll;
  const bool skipped = (status & kStatusDataSkipped) != 0;
  if (skipped && g_have_fresh && !g_have_held) {
    for (uint8_t i = 0; i < 6; ++i) g_held[i] = bytes[1 + i];
    g_have_held = true;
    ++g_read_since_fresh;
    return poll;
  }
  for (uint8_t i = 0; i < 6; ++i) poll.registers[i] = bytes[1 + i];
  poll.reading = true;
  uint8_t lost = 0;
  const bool fresh = previous_ok && !skipped;
  if (g_have_fresh && (fresh || g_have_held)) {
    // Results placed since the last fresh one, this one included, less those read.
    const uint32_t placed = (now_us - g_fresh_us + g_period_us / 2) / g_period_us;
    const uint32_t read = g_read_since_fresh + 1u;
    lost = clamp(placed > read ? placed - read : 0);
  }
  if (g_have_held) {
    for (uint8_t i = 0; i < 6; ++i) poll.earlier_registers[i] = g_held[i];
    poll.earlier = true;
    poll.earlier_lost = lost;
    g_have_held = false;
  } else {
    poll.lost = lost;
  }
  if (fresh) {
    g_have_fresh = true;
    g_fresh_us = now_us;
    g_read_since_fresh = 0;
  } else if (poll.earlier) {
    g_have_fresh = false;  // the losses are counted, from an estimate: start a new reference
  } else {
    ++g_read_since_fresh;
  }
  return poll;
}

}  // namespace bridge
