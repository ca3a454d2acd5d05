// QMC5883L (QST, 0x0D) in continuous mode at a fixed output data rate, read on its DRDY bit.
#pragma once

#include <stdint.h>

#include "sensor.h"

namespace bridge {

// Output data rate in Hz at start-up and after a reset: 10, 50, 100 or 200 (control register 1,
// ODR); the set-rate command picks another at run time.
#ifndef MAGCAL_BRIDGE_QMC_ODR_HZ
#define MAGCAL_BRIDGE_QMC_ODR_HZ 50
#endif
static_assert(MAGCAL_BRIDGE_QMC_ODR_HZ == 10 || MAGCAL_BRIDGE_QMC_ODR_HZ == 50 ||
                  MAGCAL_BRIDGE_QMC_ODR_HZ == 100 || MAGCAL_BRIDGE_QMC_ODR_HZ == 200,
              "the QMC5883L's output data rates are 10, 50, 100 and 200 Hz");

const uint8_t kQmcDefaultGainCode = 0;  // CR1 RNG = 00: +-2 G, 12000 LSB/gauss (Earth's field fits)

// True when a chip at 0x0D reads 0xFF in its chip-id register and took the configuration.
bool qmc_detect(uint32_t now_us);
// Call often: polls the status register about once a millisecond.
Poll qmc_poll(uint32_t now_us);

// Settings now in effect.
uint8_t qmc_rate_hz();
uint8_t qmc_gain_code();
// Back to the build's rate and the default range (taken at the next qmc_detect).
void qmc_defaults();
// The chip's own soft reset (CR2 SOFT_RST): every register back to its power-on value.
bool qmc_soft_reset();

// For commands (as hmc_flush / hmc_restart): hand back a result already placed, then change
// CR1, then start tracking results afresh so the change costs no false gap.
void qmc_flush(Poll& out);
bool qmc_restart(uint32_t now_us);
bool qmc_set_rate(uint8_t rate_hz);
bool qmc_set_gain(uint8_t gain_code);

}  // namespace bridge
