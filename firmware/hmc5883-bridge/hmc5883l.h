// HMC5883L (Honeywell, 0x1E) in single-measurement mode, paced by the bridge's clock.
#pragma once

#include <stdint.h>

#include "sensor.h"

namespace bridge {

// Output rate in Hz at start-up and after a reset: the bridge triggers one measurement per
// period. Single-measurement mode allows up to 160 Hz (datasheet, "Single-Measurement Mode");
// at run time the set-rate command picks one of command.h's rates.
#ifndef MAGCAL_BRIDGE_HMC_RATE_HZ
#define MAGCAL_BRIDGE_HMC_RATE_HZ 75
#endif
static_assert(MAGCAL_BRIDGE_HMC_RATE_HZ >= 1 && MAGCAL_BRIDGE_HMC_RATE_HZ <= 160,
              "the HMC5883L measures at most 160 times a second");

const uint8_t kHmcDefaultGainCode = 1;  // CRB GN = 1: +-1.3 Ga, 1090 LSB/gauss, the chip's default

// True when an HMC5883L answers with "H43" and took the current rate and gain.
bool hmc_detect(uint32_t now_us);
// Call often: does its work once per period and says what it got.
Poll hmc_poll(uint32_t now_us);

// Settings now in effect.
uint8_t hmc_rate_hz();
uint8_t hmc_gain_code();
// Back to the build's rate and the chip's default gain (taken at the next hmc_detect).
void hmc_defaults();

// For commands, which change the chip between two measurements: hmc_flush finishes the
// measurement in flight and hands it back in `out` (to be sent first); hmc_restart starts
// measuring again, one period from now (so the pause is not counted as lost slots).
void hmc_flush(Poll& out);
bool hmc_restart(uint32_t now_us);
// Call between hmc_flush and hmc_restart. False: the chip did not answer.
bool hmc_set_rate(uint8_t rate_hz);
bool hmc_set_gain(uint8_t gain_code);
// The datasheet's self-test at gain 5: payload[MAGCAL_SELF_TEST_PAYLOAD] as command.h says.
bool hmc_self_test(uint8_t* payload);

}  // namespace bridge
