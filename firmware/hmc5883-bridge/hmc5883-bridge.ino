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
#include <Arduino.h>

#include "hmc5883l.h"
#include "i2c_bus.h"
#include "qmc5883l.h"
#include "sensor.h"

#if __has_include("frame.h")
#include "frame.h"  // copied next to the sketch
#else
#include <magcal/protocol/frame.h>  // -I<repo>/protocol/include
#endif

namespace {

enum class Sensor : uint8_t {
  none,      // no chip answered: heartbeats, detection every kDetectEveryMs
  hmc5883l,  // an HMC5883L at 0x1E
  qmc5883l,  // a QMC5883L at 0x0D
};

const uint32_t kSerialBaud = 115200;     // 200 frames/s * 16 bytes = 3200 B/s, a third of the line
const uint32_t kDetectEveryMs = 250;     // also the heartbeat period
const uint32_t kSilentForUs = 250000UL;  // a chip that long without an ACK is unplugged
const uint8_t kLedPin = LED_BUILTIN;

Sensor g_sensor = Sensor::none;
uint16_t g_sequence = 0;  // the next measurement's sequence number
uint32_t g_last_detect_ms = 0;
uint32_t g_last_answer_us = 0;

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

void poll_sensor() {
  const uint32_t now_us = micros();
  const bool hmc = g_sensor == Sensor::hmc5883l;
  const bridge::Poll poll = hmc ? bridge::hmc_poll(now_us) : bridge::qmc_poll(now_us);
  const uint8_t chip_id = hmc ? MAGCAL_CHIP_HMC5883L : MAGCAL_CHIP_QMC5883L;
  const uint8_t gain_code = hmc ? bridge::kHmcGainCode : bridge::kQmcGainCode;
  if (poll.earlier) {
    g_sequence = static_cast<uint16_t>(g_sequence + poll.earlier_lost);
    send(chip_id, gain_code, poll.earlier_registers);
  }
  g_sequence = static_cast<uint16_t>(g_sequence + poll.lost);
  if (poll.reading) send(chip_id, gain_code, poll.registers);
  if (!poll.asked) return;
  if (poll.answered) {
    g_last_answer_us = now_us;
  } else if (now_us - g_last_answer_us > kSilentForUs) {
    g_sensor = Sensor::none;  // unplugged: back to heartbeats and detection
    g_last_detect_ms = millis();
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
  if (g_sensor != Sensor::none) {
    poll_sensor();
    return;
  }
  if (millis() - g_last_detect_ms >= kDetectEveryMs) {
    g_last_detect_ms = millis();
    detect();
  }
}
