/* frame.h and command.h compiled as C99, as the bridge firmware's toolchain may: the encoder must
 * produce the golden frame (the same bytes as binary_test.cpp) and the CRC its catalogue check
 * value. */
#include <stdio.h>
#include <string.h>

#include "magcal/protocol/command.h"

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
  {
    /* set_rate 160 Hz, sequence 2, and its ack (the same bytes as command_test.cpp) */
    static const uint8_t set_rate[10] = {0xA5, 0x5C, 0x01, 0x04, 0x00,
                                         0x02, 0x02, 0xA0, 0x7F, 0x5E};
    static const uint8_t ack[11] = {0xA5, 0x5B, 0x01, 0x05, 0x00, 0x02,
                                    0x02, 0x00, 0xA0, 0x3C, 0x4C};
    const uint8_t rate = 160;
    uint8_t out[MAGCAL_ACK_MAX_SIZE];
    int16_t low = 0, high = 0;
    if (magcal_command_encode(out, 2, MAGCAL_CMD_SET_RATE, &rate, 1) != sizeof set_rate ||
        memcmp(out, set_rate, sizeof set_rate) != 0) {
      fputs("command.h as C: command differs from the golden bytes\n", stderr);
      return 1;
    }
    if (magcal_ack_encode(out, 2, MAGCAL_CMD_SET_RATE, MAGCAL_ACK_OK, &rate, 1) != sizeof ack ||
        memcmp(out, ack, sizeof ack) != 0) {
      fputs("command.h as C: ack differs from the golden bytes\n", stderr);
      return 1;
    }
    magcal_hmc5883l_self_test_limits(5, &low, &high);
    if (low != 243 || high != 575) {
      fputs("command.h as C: self-test limits at gain 5 are not 243..575\n", stderr);
      return 1;
    }
  }
  puts("frame.h and command.h as C99: ok");
  return 0;
}
