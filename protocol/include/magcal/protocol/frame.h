/* The `binary` frame of magcal bridges, version 1 -- the one definition of the wire format
 * (protocol/FORMAT.md explains it). Plain C99 with static inline functions and no library
 * calls, so an Arduino sketch, the simulator, the tests and the decoder share it.
 *
 *   offset  size  field
 *   0       2     sync 0xA5 0x5A
 *   2       1     version (1)
 *   3       1     length: bytes from offset 4 up to the CRC (10 in version 1)
 *   4       2     sequence number, big-endian, +1 per frame, wraps at 65536
 *   6       1     chip id (MAGCAL_CHIP_*; MAGCAL_CHIP_NONE = a heartbeat: bridge alive, no sensor)
 *   7       1     gain code (HMC5883L: CRB GN bits 0..7; QMC5883L: CR1 RNG 0 = +-2 G, 1 = +-8 G)
 *   8       6     the chip's data registers verbatim, in the chip's order
 *                 HMC5883L: regs 0x03..0x08 = X, Z, Y, each big-endian int16
 *                 QMC5883L: regs 0x00..0x05 = X, Y, Z, each little-endian int16
 *   14      2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)
 *                 over offsets 2..13, big-endian
 */
#ifndef MAGCAL_PROTOCOL_FRAME_H
#define MAGCAL_PROTOCOL_FRAME_H

#include <stddef.h>
#include <stdint.h>

#define MAGCAL_FRAME_SYNC0 0xA5u
#define MAGCAL_FRAME_SYNC1 0x5Au
#define MAGCAL_FRAME_VERSION 1u
#define MAGCAL_FRAME_LENGTH_V1 10u /* bytes from offset 4 up to the CRC */
#define MAGCAL_FRAME_SIZE 16u      /* whole version-1 frame, sync to CRC */
#define MAGCAL_FRAME_CRC_OFFSET 14u
#define MAGCAL_FRAME_DATA_OFFSET 8u

#define MAGCAL_CHIP_HMC5883L 0u
#define MAGCAL_CHIP_QMC5883L 1u
/* A heartbeat: the bridge runs but no sensor answers. Gain code 0, data registers all zero; the
 * sequence number is the one the next measurement will carry (a heartbeat is not a reading, so
 * it neither advances nor checks the count). */
#define MAGCAL_CHIP_NONE 0xFFu
/* How often a bridge with no sensor sends a heartbeat (and looks for a sensor again), in ms. */
#define MAGCAL_HEARTBEAT_PERIOD_MS 250u

/* HMC5883L overflow: an axis reads -4096 when its ADC over/underflows (datasheet, data output
 * registers). */
#define MAGCAL_HMC5883L_OVERFLOW (-4096)

/* Casts that are C in C and static_cast in C++ (our C++ builds warn on C-style casts). */
#ifdef __cplusplus
#define MAGCAL_U8(v) static_cast<uint8_t>(v)
#define MAGCAL_U16(v) static_cast<uint16_t>(v)
#define MAGCAL_UINT(v) static_cast<unsigned>(v)
extern "C" {
#else
#define MAGCAL_U8(v) ((uint8_t)(v))
#define MAGCAL_U16(v) ((uint16_t)(v))
#define MAGCAL_UINT(v) ((unsigned)(v))
#endif

/* CRC-16/CCITT-FALSE, bitwise (small enough for an AVR; the decoder uses a table). */
static inline uint16_t magcal_crc16_ccitt_false(const uint8_t* data, size_t size) {
  unsigned crc = 0xFFFFu;
  size_t i;
  for (i = 0; i < size; ++i) {
    int bit;
    crc ^= MAGCAL_UINT(data[i]) << 8u;
    for (bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000u) ? ((crc << 1u) ^ 0x1021u) : (crc << 1u);
    }
    crc &= 0xFFFFu;
  }
  return MAGCAL_U16(crc);
}

/* Writes one frame into out[MAGCAL_FRAME_SIZE]. `registers` are the 6 data register bytes
 * exactly as read from the chip (HMC5883L from 0x03, QMC5883L from 0x00). Returns the size. */
static inline size_t magcal_frame_encode(uint8_t* out, uint16_t sequence, uint8_t chip_id,
                                         uint8_t gain_code, const uint8_t* registers) {
  uint16_t crc;
  size_t i;
  out[0] = MAGCAL_FRAME_SYNC0;
  out[1] = MAGCAL_FRAME_SYNC1;
  out[2] = MAGCAL_FRAME_VERSION;
  out[3] = MAGCAL_FRAME_LENGTH_V1;
  out[4] = MAGCAL_U8(sequence >> 8);
  out[5] = MAGCAL_U8(sequence & 0xFFu);
  out[6] = chip_id;
  out[7] = gain_code;
  for (i = 0; i < 6; ++i) out[MAGCAL_FRAME_DATA_OFFSET + i] = registers[i];
  crc = magcal_crc16_ccitt_false(out + 2, MAGCAL_FRAME_CRC_OFFSET - 2);
  out[MAGCAL_FRAME_CRC_OFFSET] = MAGCAL_U8(crc >> 8);
  out[MAGCAL_FRAME_CRC_OFFSET + 1] = MAGCAL_U8(crc & 0xFFu);
  return MAGCAL_FRAME_SIZE;
}

/* Writes one heartbeat frame (MAGCAL_CHIP_NONE) into out[MAGCAL_FRAME_SIZE]. Returns the size. */
static inline size_t magcal_heartbeat_encode(uint8_t* out, uint16_t next_sequence) {
  static const uint8_t kNoRegisters[6] = {0, 0, 0, 0, 0, 0};
  return magcal_frame_encode(out, next_sequence, MAGCAL_CHIP_NONE, 0u, kNoRegisters);
}

/* Packs x, y, z counts into the 6 register bytes in the chip's own order (for the simulator and
 * tests; the firmware copies the registers it read verbatim). */
static inline void magcal_pack_registers(uint8_t* registers, uint8_t chip_id, int16_t x, int16_t y,
                                         int16_t z) {
  uint16_t ux = MAGCAL_U16(x), uy = MAGCAL_U16(y), uz = MAGCAL_U16(z);
  if (chip_id == MAGCAL_CHIP_QMC5883L) { /* X, Y, Z little-endian */
    registers[0] = MAGCAL_U8(ux & 0xFFu);
    registers[1] = MAGCAL_U8(ux >> 8);
    registers[2] = MAGCAL_U8(uy & 0xFFu);
    registers[3] = MAGCAL_U8(uy >> 8);
    registers[4] = MAGCAL_U8(uz & 0xFFu);
    registers[5] = MAGCAL_U8(uz >> 8);
  } else { /* HMC5883L: X, Z, Y big-endian */
    registers[0] = MAGCAL_U8(ux >> 8);
    registers[1] = MAGCAL_U8(ux & 0xFFu);
    registers[2] = MAGCAL_U8(uz >> 8);
    registers[3] = MAGCAL_U8(uz & 0xFFu);
    registers[4] = MAGCAL_U8(uy >> 8);
    registers[5] = MAGCAL_U8(uy & 0xFFu);
  }
}

#ifdef __cplusplus
}
#endif

#endif /* MAGCAL_PROTOCOL_FRAME_H */
