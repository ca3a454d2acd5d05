// QMC5883L (QST, 0x0D) in continuous mode at a fixed output data rate, read on its DRDY bit.
#pragma once

#include <stdint.h>

#include "sensor.h"

namespace bridge {

// Output data rate in Hz: 10, 50, 100 or 200 (control register 1, ODR).
#ifndef MAGCAL_BRIDGE_QMC_ODR_HZ
#define MAGCAL_BRIDGE_QMC_ODR_HZ 50
#endif
static_assert(MAGCAL_BRIDGE_QMC_ODR_HZ == 10 || MAGCAL_BRIDGE_QMC_ODR_HZ == 50 ||
                  MAGCAL_BRIDGE_QMC_ODR_HZ == 100 || MAGCAL_BRIDGE_QMC_ODR_HZ == 200,
              "the QMC5883L's output data rates are 10, 50, 100 and 200 Hz");

const uint8_t kQmcGainCode = 0;  // CR1 RNG = 00: +-2 G, 12000 LSB/gauss (Earth's field fits)

// True when a chip at 0x0D reads 0xFF in its chip-id register and took the configuration.
bool qmc_detect(uint32_t now_us);
// Call often: polls the status register about once a millisecond.
Poll qmc_poll(uint32_t now_us);

}  // namespace bridge
