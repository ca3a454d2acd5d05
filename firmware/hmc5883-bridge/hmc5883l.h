// HMC5883L (Honeywell, 0x1E) in single-measurement mode, paced by the bridge's clock.
#pragma once

#include <stdint.h>

#include "sensor.h"

namespace bridge {

// Output rate in Hz: the bridge triggers one measurement per period. Single-measurement mode
// allows up to 160 Hz (datasheet, "Single-Measurement Mode").
#ifndef MAGCAL_BRIDGE_HMC_RATE_HZ
#define MAGCAL_BRIDGE_HMC_RATE_HZ 75
#endif
static_assert(MAGCAL_BRIDGE_HMC_RATE_HZ >= 1 && MAGCAL_BRIDGE_HMC_RATE_HZ <= 160,
              "the HMC5883L measures at most 160 times a second");

const uint8_t kHmcGainCode = 1;  // CRB GN = 1: +-1.3 Ga, 1090 LSB/gauss, the chip's default

// True when an HMC5883L answers with "H43" and took its configuration and first trigger.
bool hmc_detect(uint32_t now_us);
// Call often: does its work once per period and says what it got.
Poll hmc_poll(uint32_t now_us);

}  // namespace bridge
