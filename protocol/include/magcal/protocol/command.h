/* Commands to a magcal bridge and its acknowledgements, version 1 -- the one definition of the
 * host -> bridge direction (protocol/FORMAT.md explains it). Plain C99 like frame.h, shared by the
 * bridge firmware, the simulator, the daemon and the tests.
 *
 * Command, host -> bridge:
 *   offset  size  field
 *   0       2     sync 0xA5 0x5C
 *   1       ...   (as frame.h) version 1, then length = bytes from offset 4 up to the CRC
 *   4       2     sequence number chosen by the host, big-endian (echoed in the ack)
 *   6       1     command code (MAGCAL_CMD_*)
 *   7       n     arguments, 0..MAGCAL_CMD_MAX_ARGS bytes (the command fixes n)
 *   7+n     2     CRC-16/CCITT-FALSE over offsets 2..6+n, big-endian
 *
 * Acknowledgement, bridge -> host (the same stream as the data frames):
 *   0       2     sync 0xA5 0x5B
 *   2       1     version 1
 *   3       1     length = bytes from offset 4 up to the CRC (4 + payload)
 *   4       2     the command's sequence number
 *   6       1     the command's code
 *   7       1     status: MAGCAL_ACK_OK, or the reason of a NAK (MAGCAL_NAK_*)
 *   8       m     payload, 0..MAGCAL_ACK_MAX_PAYLOAD bytes (OK only; a NAK has none)
 *   8+m     2     CRC-16/CCITT-FALSE over offsets 2..7+m, big-endian
 */
#ifndef MAGCAL_PROTOCOL_COMMAND_H
#define MAGCAL_PROTOCOL_COMMAND_H

#include "frame.h"

#ifdef __cplusplus
#define MAGCAL_I16(v) static_cast<int16_t>(v)
#else
#define MAGCAL_I16(v) ((int16_t)(v))
#endif

#define MAGCAL_COMMAND_SYNC1 0x5Cu /* after MAGCAL_FRAME_SYNC0 */
#define MAGCAL_ACK_SYNC1 0x5Bu     /* after MAGCAL_FRAME_SYNC0 */
#define MAGCAL_COMMAND_VERSION 1u
#define MAGCAL_CMD_MAX_ARGS 4u
#define MAGCAL_ACK_MAX_PAYLOAD 16u
/* Largest frames, sync to CRC. */
#define MAGCAL_COMMAND_MAX_SIZE (7u + MAGCAL_CMD_MAX_ARGS + 2u)
#define MAGCAL_ACK_MAX_SIZE (8u + MAGCAL_ACK_MAX_PAYLOAD + 2u)
/* The bridge's serial receive buffer: the Arduino core's SERIAL_RX_BUFFER_SIZE on an ATmega328P
 * (HardwareSerial.h). Its ring holds one byte less, and a byte arriving when it is full is dropped
 * without a NAK, e.g. while a self-test blocks the sketch for ~40 ms. So a host keeps at most
 * MAGCAL_BRIDGE_RX_BUFFER - 1 bytes of commands unanswered (written, neither acked nor timed out).
 */
#define MAGCAL_BRIDGE_RX_BUFFER 64u

/* Command codes; the argument bytes, and the payload of the OK ack. */
#define MAGCAL_CMD_IDENTIFY 0x01u
/* no args; ack: fw major, fw minor, chip id (MAGCAL_CHIP_*), 3 chip id bytes (HMC5883L "H43",
 * QMC5883L register 0x0D then 0, 0; none: 0, 0, 0), rate Hz, gain code, flags */
#define MAGCAL_IDENTIFY_PAYLOAD 9u
#define MAGCAL_IDENTIFY_FLAG_STREAMING 0x01u
#define MAGCAL_CMD_SET_RATE 0x02u  /* arg: rate Hz; ack: the rate in effect (1 byte) */
#define MAGCAL_CMD_SET_RANGE 0x03u /* arg: gain code; ack: the gain code in effect (1 byte) */
#define MAGCAL_CMD_STREAM 0x04u    /* arg: 1 start, 0 stop; ack: 1 or 0 (1 byte) */
#define MAGCAL_CMD_SELF_TEST 0x05u
/* no args; ack: gain code used, then positive-bias x, y, z and negative-bias x, y, z, each a
 * big-endian int16 in counts, in x, y, z order (not the chip's register order) */
#define MAGCAL_SELF_TEST_PAYLOAD 13u
#define MAGCAL_CMD_RESET                                                  \
  0x06u /* no args; ack: none. The sensor is reset and set up anew at the \
         * bridge's default rate and range. */

/* Ack status. */
#define MAGCAL_ACK_OK 0x00u
#define MAGCAL_NAK_UNKNOWN_COMMAND 0x01u   /* no such command code */
#define MAGCAL_NAK_MALFORMED 0x02u         /* wrong number of argument bytes for the command */
#define MAGCAL_NAK_BAD_CRC 0x03u           /* sequence and code as received, unverified */
#define MAGCAL_NAK_UNSUPPORTED_VALUE 0x04u /* a rate or gain code the chip does not have */
#define MAGCAL_NAK_NOT_SUPPORTED 0x05u     /* the chip lacks the function (QMC5883L self-test) */
#define MAGCAL_NAK_NO_SENSOR 0x06u         /* no sensor answers the bridge */
#define MAGCAL_NAK_SENSOR_ERROR 0x07u      /* the sensor stopped answering during the command */

/* Output rates a chip can be set to, in Hz. HMC5883L: single-measurement mode paced by the
 * bridge, up to 160 Hz (datasheet, "Single-Measurement Mode"); 15, 30 and 75 are also its
 * continuous-mode rates. QMC5883L: its control register 1 ODR values. */
static inline int magcal_rate_supported(uint8_t chip_id, unsigned rate_hz) {
  if (chip_id == MAGCAL_CHIP_HMC5883L)
    return rate_hz == 15u || rate_hz == 30u || rate_hz == 75u || rate_hz == 160u;
  if (chip_id == MAGCAL_CHIP_QMC5883L)
    return rate_hz == 10u || rate_hz == 50u || rate_hz == 100u || rate_hz == 200u;
  return 0;
}

/* Gain codes a chip has (frame.h's gain code: HMC5883L CRB GN 0..7, QMC5883L RNG 0..1). */
static inline int magcal_gain_supported(uint8_t chip_id, unsigned gain_code) {
  if (chip_id == MAGCAL_CHIP_HMC5883L) return gain_code <= 7u;
  if (chip_id == MAGCAL_CHIP_QMC5883L) return gain_code <= 1u;
  return 0;
}

/* HMC5883L self-test pass limits in counts at a gain code, for the magnitude of each axis under
 * positive or negative bias. The datasheet ("Self Test Operation" and the specification table)
 * gives 243..575 counts at gain 5 (390 LSB/Ga) and says to scale them with the gain; the bias
 * field is about 1.16 Ga on X and Y and 1.08 Ga on Z (452 and 421 counts at gain 5). */
#define MAGCAL_HMC5883L_SELF_TEST_GAIN 5u
static inline void magcal_hmc5883l_self_test_limits(unsigned gain_code, int16_t* low,
                                                    int16_t* high) {
  static const uint16_t kLsbPerGauss[8] = {1370, 1090, 820, 660, 440, 390, 330, 230};
  const uint32_t lsb = kLsbPerGauss[gain_code & 7u];
  /* rounded to the nearest count */
  *low = MAGCAL_I16((243u * lsb + 195u) / 390u);
  *high = MAGCAL_I16((575u * lsb + 195u) / 390u);
}

/* Writes a command frame into out[MAGCAL_COMMAND_MAX_SIZE]; `arg_count` <= MAGCAL_CMD_MAX_ARGS.
 * Returns its size (0 when arg_count is too large). */
static inline size_t magcal_command_encode(uint8_t* out, uint16_t sequence, uint8_t command,
                                           const uint8_t* args, size_t arg_count) {
  size_t i, size;
  uint16_t crc;
  if (arg_count > MAGCAL_CMD_MAX_ARGS) return 0;
  out[0] = MAGCAL_FRAME_SYNC0;
  out[1] = MAGCAL_COMMAND_SYNC1;
  out[2] = MAGCAL_COMMAND_VERSION;
  out[3] = MAGCAL_U8(3u + arg_count);
  out[4] = MAGCAL_U8(sequence >> 8);
  out[5] = MAGCAL_U8(sequence & 0xFFu);
  out[6] = command;
  for (i = 0; i < arg_count; ++i) out[7 + i] = args[i];
  size = 7u + arg_count;
  crc = magcal_crc16_ccitt_false(out + 2, size - 2);
  out[size] = MAGCAL_U8(crc >> 8);
  out[size + 1] = MAGCAL_U8(crc & 0xFFu);
  return size + 2;
}

/* Writes an ack (status MAGCAL_ACK_OK with a payload) or a NAK (a MAGCAL_NAK_* status, payload
 * ignored) into out[MAGCAL_ACK_MAX_SIZE]. Returns its size (0 when the payload is too large). */
static inline size_t magcal_ack_encode(uint8_t* out, uint16_t sequence, uint8_t command,
                                       uint8_t status, const uint8_t* payload,
                                       size_t payload_size) {
  size_t i, size;
  uint16_t crc;
  if (status != MAGCAL_ACK_OK) payload_size = 0;
  if (payload_size > MAGCAL_ACK_MAX_PAYLOAD) return 0;
  out[0] = MAGCAL_FRAME_SYNC0;
  out[1] = MAGCAL_ACK_SYNC1;
  out[2] = MAGCAL_COMMAND_VERSION;
  out[3] = MAGCAL_U8(4u + payload_size);
  out[4] = MAGCAL_U8(sequence >> 8);
  out[5] = MAGCAL_U8(sequence & 0xFFu);
  out[6] = command;
  out[7] = status;
  for (i = 0; i < payload_size; ++i) out[8 + i] = payload[i];
  size = 8u + payload_size;
  crc = magcal_crc16_ccitt_false(out + 2, size - 2);
  out[size] = MAGCAL_U8(crc >> 8);
  out[size + 1] = MAGCAL_U8(crc & 0xFFu);
  return size + 2;
}

/* Puts a big-endian int16 at p[0..1] (self-test payload). */
static inline void magcal_put_i16_be(uint8_t* p, int16_t value) {
  const uint16_t u = MAGCAL_U16(value);
  p[0] = MAGCAL_U8(u >> 8);
  p[1] = MAGCAL_U8(u & 0xFFu);
}

#endif /* MAGCAL_PROTOCOL_COMMAND_H */
