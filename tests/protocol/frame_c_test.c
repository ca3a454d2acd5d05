/* frame.h compiled as C99, as the bridge firmware's toolchain may: the encoder must produce the
 * golden frame (the same bytes as binary_test.cpp) and the CRC its catalogue check value. */
#include <stdio.h>
#include <string.h>

#include "magcal/protocol/frame.h"

int main(void) {
  static const uint8_t golden[MAGCAL_FRAME_SIZE] = {0xA5, 0x5A, 0x01, 0x0A, 0x01, 0x02, 0x00, 0x01,
                                                    0x00, 0x64, 0x01, 0x2C, 0xFF, 0xFB, 0xDC, 0xB0};
  static const uint8_t check[9] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  uint8_t registers[6];
  uint8_t frame[MAGCAL_FRAME_SIZE];
  magcal_pack_registers(registers, MAGCAL_CHIP_HMC5883L, 100, -5, 300);
  if (magcal_frame_encode(frame, 0x0102, MAGCAL_CHIP_HMC5883L, 1, registers) != MAGCAL_FRAME_SIZE ||
      memcmp(frame, golden, sizeof golden) != 0) {
    fputs("frame.h as C: encoded frame differs from the golden bytes\n", stderr);
    return 1;
  }
  if (magcal_crc16_ccitt_false(check, sizeof check) != 0x29B1u) {
    fputs("frame.h as C: CRC-16/CCITT-FALSE check value is not 0x29B1\n", stderr);
    return 1;
  }
  puts("frame.h as C99: ok");
  return 0;
}
