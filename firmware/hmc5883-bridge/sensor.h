// What a chip driver tells the main loop after one poll.
#pragma once

#include <stdint.h>

namespace bridge {

struct Poll {
  bool reading = false;   // registers[] hold a new measurement, never sent before
  uint8_t gain_code = 0;  // the gain the measurement in registers[] (and earlier_) was made at
  uint8_t lost = 0;       // measurements lost before this poll (read failures, missed slots)
  bool asked = false;     // the chip was addressed in this poll (else: not time yet)
  bool answered = false;  // ... and it acknowledged; asked but not answered: a gap, or unplugged
  uint8_t registers[6];   // the chip's six data registers verbatim, when `reading`
  // An earlier measurement held back until the number lost before it was known; it goes out
  // first, after `earlier_lost` lost ones.
  bool earlier = false;
  uint8_t earlier_lost = 0;
  uint8_t earlier_registers[6];
};

}  // namespace bridge
