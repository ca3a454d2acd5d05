// hmc5883-bridge: reads an HMC5883L or a QMC5883L (most "HMC5883L" GY-271 boards sold today
// carry the QMC) over I2C and sends magcal `binary` frames over USB serial
// (protocol/FORMAT.md). The frame encoder is protocol/include/magcal/protocol/frame.h, the same
// header the host uses; see README.md for how the build finds it.
//
// The loop: with no chip, detect one every 250 ms and send a heartbeat frame meanwhile (so the
// host can tell "bridge alive, no sensor" from "no bridge"); with a chip, poll it and send each
// measurement once. The sequence number counts measurements: +1 per frame sent and +1 per
// measurement lost, so the host's sequence_gaps are real losses. A chip silent for 250 ms is
// taken as unplugged and detected again.
//
// Commands (protocol/FORMAT.md, command.h) are read from the UART between polls and answered
// with one ack frame each; a command the bridge cannot carry out gets a NAK and the stream goes
// on. A command that changes the chip first sends the measurement in flight (at the gain it was
// made with), then changes the chip, then measures again one period later, so the pause is no
// gap in the sequence.
#include <Arduino.h>

#include "command_parser.h"
#include "hmc5883l.h"
#include "i2c_bus.h"
#include "qmc5883l.h"
#include "sensor.h"

#if __has_include("frame.h")
#include "frame.h"  // copied next to the sketch
#else
#include <magcal/protocol/frame.h>  // -I<repo>/protocol/include
#endif

// The host keeps its unanswered commands within this many bytes (command.h); a smaller receive
// buffer would drop some of them while the sketch is busy.
static_assert(SERIAL_RX_BUFFER_SIZE >= MAGCAL_BRIDGE_RX_BUFFER,
              "the serial receive buffer is smaller than hosts assume");

namespace {

enum class Sensor : uint8_t {
  none,      // no chip answered: heartbeats, detection every kDetectEveryMs
  hmc5883l,  // an HMC5883L at 0x1E
  qmc5883l,  // a QMC5883L at 0x0D
};

const uint32_t kSerialBaud = 115200;  // 200 frames/s * 16 bytes = 3200 B/s, a third of the line
const uint32_t kDetectEveryMs = MAGCAL_HEARTBEAT_PERIOD_MS;  // a heartbeat each time
const uint32_t kSilentForUs = 250000UL;  // a chip that long without an ACK is unplugged
const uint8_t kLedPin = LED_BUILTIN;
// identify's firmware version: 1.0 is the first with commands.
const uint8_t kFirmwareMajor = 1;
const uint8_t kFirmwareMinor = 0;

Sensor g_sensor = Sensor::none;
uint16_t g_sequence = 0;  // the next measurement's sequence number
uint32_t g_last_detect_ms = 0;
uint32_t g_last_answer_us = 0;
bool g_streaming = true;  // false after a stop command: the sensor is left alone, nothing is sent
bridge::CommandParser g_parser;

uint8_t chip_id() {
  switch (g_sensor) {
    case Sensor::hmc5883l:
      return MAGCAL_CHIP_HMC5883L;
    case Sensor::qmc5883l:
      return MAGCAL_CHIP_QMC5883L;
    case Sensor::none:
      break;
  }
  return MAGCAL_CHIP_NONE;
}

void send(uint8_t chip_id, uint8_t gain_code, const uint8_t* registers) {
  uint8_t frame[MAGCAL_FRAME_SIZE];
  magcal_frame_encode(frame, g_sequence++, chip_id, gain_code, registers);
  Serial.write(frame, sizeof frame);
}

void send_heartbeat() {
  uint8_t frame[MAGCAL_FRAME_SIZE];
  magcal_heartbeat_encode(frame, g_sequence);
  Serial.write(frame, sizeof frame);
}

void detect() {
  const uint32_t now_us = micros();
  if (bridge::hmc_detect(now_us)) {
    g_sensor = Sensor::hmc5883l;
  } else if (bridge::qmc_detect(now_us)) {
    g_sensor = Sensor::qmc5883l;
  } else {
    digitalWrite(kLedPin, !digitalRead(kLedPin));  // blink while there is no chip
    send_heartbeat();
    return;
  }
  digitalWrite(kLedPin, LOW);
  g_last_answer_us = now_us;
}

// Sends what a poll (or a flush) brought, in order.
void send_poll(const bridge::Poll& poll) {
  const uint8_t id = chip_id();
  if (poll.earlier) {
    g_sequence = static_cast<uint16_t>(g_sequence + poll.earlier_lost);
    send(id, poll.gain_code, poll.earlier_registers);
  }
  g_sequence = static_cast<uint16_t>(g_sequence + poll.lost);
  if (poll.reading) send(id, poll.gain_code, poll.registers);
}

void poll_sensor() {
  const uint32_t now_us = micros();
  const bool hmc = g_sensor == Sensor::hmc5883l;
  const bridge::Poll poll = hmc ? bridge::hmc_poll(now_us) : bridge::qmc_poll(now_us);
  send_poll(poll);
  if (!poll.asked) return;
  if (poll.answered) {
    g_last_answer_us = now_us;
  } else if (now_us - g_last_answer_us > kSilentForUs) {
    g_sensor = Sensor::none;  // unplugged: back to heartbeats and detection
    g_last_detect_ms = millis();
  }
}

void send_ack(const bridge::CommandFrame& command, uint8_t status, const uint8_t* payload = nullptr,
              uint8_t payload_size = 0) {
  uint8_t frame[MAGCAL_ACK_MAX_SIZE];
  const size_t size =
      magcal_ack_encode(frame, command.sequence, command.command, status, payload, payload_size);
  Serial.write(frame, size);
}

void flush_sensor() {
  bridge::Poll flushed;
  if (g_sensor == Sensor::hmc5883l) bridge::hmc_flush(flushed);
  if (g_sensor == Sensor::qmc5883l) bridge::qmc_flush(flushed);
  send_poll(flushed);
}

void restart_sensor() {
  const uint32_t now_us = micros();
  if (g_sensor == Sensor::hmc5883l) bridge::hmc_restart(now_us);
  if (g_sensor == Sensor::qmc5883l) bridge::qmc_restart(now_us);
  g_last_answer_us = now_us;
}

// The payload of identify (command.h).
void identify(const bridge::CommandFrame& command) {
  const bool hmc = g_sensor == Sensor::hmc5883l;
  const bool qmc = g_sensor == Sensor::qmc5883l;
  uint8_t payload[MAGCAL_IDENTIFY_PAYLOAD] = {
      kFirmwareMajor,
      kFirmwareMinor,
      chip_id(),
      0,
      0,
      0,
      0,
      0,
      static_cast<uint8_t>(g_streaming ? MAGCAL_IDENTIFY_FLAG_STREAMING : 0u)};
  if (hmc) {
    payload[3] = 'H';  // the ID registers the detection checked
    payload[4] = '4';
    payload[5] = '3';
  } else if (qmc) {
    payload[3] = 0xFF;  // chip-id register 0x0D
  }
  payload[6] = qmc ? bridge::qmc_rate_hz() : bridge::hmc_rate_hz();
  payload[7] = qmc ? bridge::qmc_gain_code() : bridge::hmc_gain_code();
  send_ack(command, MAGCAL_ACK_OK, payload, sizeof payload);
}

// Rate and range: checked against the chip's values (command.h), then set between two
// measurements.
void configure(const bridge::CommandFrame& command) {
  const uint8_t value = command.args[0];
  const bool rate = command.command == MAGCAL_CMD_SET_RATE;
  if (g_sensor == Sensor::none) return send_ack(command, MAGCAL_NAK_NO_SENSOR);
  if (rate ? !magcal_rate_supported(chip_id(), value) : !magcal_gain_supported(chip_id(), value))
    return send_ack(command, MAGCAL_NAK_UNSUPPORTED_VALUE);
  if (g_streaming) flush_sensor();
  const bool hmc = g_sensor == Sensor::hmc5883l;
  bool ok;
  if (rate) {
    ok = hmc ? bridge::hmc_set_rate(value) : bridge::qmc_set_rate(value);
  } else {
    ok = hmc ? bridge::hmc_set_gain(value) : bridge::qmc_set_gain(value);
  }
  restart_sensor();
  if (!ok) return send_ack(command, MAGCAL_NAK_SENSOR_ERROR);
  send_ack(command, MAGCAL_ACK_OK, &value, 1);
}

void self_test(const bridge::CommandFrame& command) {
  if (g_sensor == Sensor::none) return send_ack(command, MAGCAL_NAK_NO_SENSOR);
  // The QMC5883L has no bias straps to test with.
  if (g_sensor == Sensor::qmc5883l) return send_ack(command, MAGCAL_NAK_NOT_SUPPORTED);
  if (g_streaming) flush_sensor();
  uint8_t payload[MAGCAL_SELF_TEST_PAYLOAD];
  const bool ok = bridge::hmc_self_test(payload);
  restart_sensor();
  if (!ok) return send_ack(command, MAGCAL_NAK_SENSOR_ERROR);
  send_ack(command, MAGCAL_ACK_OK, payload, sizeof payload);
}

void stream(const bridge::CommandFrame& command) {
  const uint8_t on = command.args[0];
  if (on > 1) return send_ack(command, MAGCAL_NAK_UNSUPPORTED_VALUE);
  if (g_streaming && !on) flush_sensor();  // the measurement in flight is still sent
  if (!g_streaming && on) restart_sensor();
  g_streaming = on != 0;
  send_ack(command, MAGCAL_ACK_OK, &on, 1);
}

// Soft reset: the chip's own (QMC5883L SOFT_RST; the HMC5883L has none, its registers are
// written anew), the bridge's rate and range back to the build's, streaming on, and the sensor
// detected again as at power-up.
void reset(const bridge::CommandFrame& command) {
  if (g_sensor != Sensor::none && g_streaming) flush_sensor();
  if (g_sensor == Sensor::qmc5883l) bridge::qmc_soft_reset();
  bridge::hmc_defaults();
  bridge::qmc_defaults();
  g_streaming = true;
  g_sensor = Sensor::none;
  send_ack(command, MAGCAL_ACK_OK);
  detect();
  g_last_detect_ms = millis();
}

// How many argument bytes each command takes; -1: no such command.
int8_t argument_count(uint8_t command) {
  switch (command) {
    case MAGCAL_CMD_IDENTIFY:
    case MAGCAL_CMD_SELF_TEST:
    case MAGCAL_CMD_RESET:
      return 0;
    case MAGCAL_CMD_SET_RATE:
    case MAGCAL_CMD_SET_RANGE:
    case MAGCAL_CMD_STREAM:
      return 1;
    default:
      return -1;
  }
}

void handle(const bridge::CommandFrame& command) {
  if (!command.crc_ok) return send_ack(command, MAGCAL_NAK_BAD_CRC);
  const int8_t args = argument_count(command.command);
  if (args < 0) return send_ack(command, MAGCAL_NAK_UNKNOWN_COMMAND);
  if (command.arg_count != args) return send_ack(command, MAGCAL_NAK_MALFORMED);
  switch (command.command) {
    case MAGCAL_CMD_IDENTIFY:
      return identify(command);
    case MAGCAL_CMD_SET_RATE:
    case MAGCAL_CMD_SET_RANGE:
      return configure(command);
    case MAGCAL_CMD_STREAM:
      return stream(command);
    case MAGCAL_CMD_SELF_TEST:
      return self_test(command);
    case MAGCAL_CMD_RESET:
      return reset(command);
  }
}

void read_commands() {
  // A bounded number of bytes per loop, so a flood from the host cannot starve the sensor.
  for (uint8_t n = 0; n < MAGCAL_COMMAND_MAX_SIZE && Serial.available() > 0; ++n) {
    g_parser.push(static_cast<uint8_t>(Serial.read()));
    bridge::CommandFrame command;
    while (g_parser.next(command)) handle(command);
  }
}

}  // namespace

void setup() {
  pinMode(kLedPin, OUTPUT);
  Serial.begin(kSerialBaud);
  bridge::i2c_begin();
  detect();
  g_last_detect_ms = millis();
}

void loop() {
  read_commands();
  if (g_sensor != Sensor::none) {
    if (g_streaming) poll_sensor();
    return;
  }
  if (millis() - g_last_detect_ms >= kDetectEveryMs) {
    g_last_detect_ms = millis();
    detect();
  }
}
