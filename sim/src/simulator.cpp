// BridgeSimulator: a magnetometer in a device turned by hand, seen through a bridge.
//
// Model: the field direction u in device axes wanders smoothly -- the device turns with an
// angular velocity that is an Ornstein-Uhlenbeck process (it speeds up, slows down, changes axis
// the way a hand does) -- either over the whole sphere or inside a cap of half-angle cap_deg
// about cap_axis. The chip reads m = S (field_ut u) + hard_iron_ut in uT (Truth), turned into
// counts by its datasheet sensitivity at the gain it is set to, plus noise, rounded to the chip's
// integer counts. The thesis model C = K (m - b) is that solved for u: true_calibration.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>

#include "magcal/protocol/frame.h"
#include "magcal/sim/simulator.hpp"

namespace magcal::sim {
namespace {

using Vec3 = std::array<double, 3>;

constexpr double kPi = 3.14159265358979323846;
// HMC5883L: 12-bit ADC, output range -2048..2047; out of range reads -4096 (datasheet).
constexpr int kHmcMin = -2048, kHmcMax = 2047;

double dot(const Vec3& a, const Vec3& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
Vec3 normalized(const Vec3& v) {
  const double n = std::sqrt(dot(v, v));
  return {v[0] / n, v[1] / n, v[2] / n};
}

double determinant(const double k[3][3]) {
  return k[0][0] * (k[1][1] * k[2][2] - k[1][2] * k[2][1]) -
         k[0][1] * (k[1][0] * k[2][2] - k[1][2] * k[2][0]) +
         k[0][2] * (k[1][0] * k[2][1] - k[1][1] * k[2][0]);
}

// inverse = adjugate / det (adjugate[r][c] = cofactor[c][r]); det != 0 (validate checks it).
void invert(const double k[3][3], double out[3][3]) {
  const double det = determinant(k);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      const int r1 = (c + 1) % 3, r2 = (c + 2) % 3, c1 = (r + 1) % 3, c2 = (r + 2) % 3;
      out[r][c] = (k[r1][c1] * k[r2][c2] - k[r1][c2] * k[r2][c1]) / det;
    }
  }
}

}  // namespace

TrueCalibration true_calibration(const Truth& truth, protocol::Chip chip, std::uint8_t gain_code,
                                 Unit units) {
  // One uT in `units`: counts by the chip's datasheet sensitivity, else the units table.
  double per_ut = 0;
  if (units == Unit::counts) {
    const auto lsb = protocol::lsb_per_gauss(chip, gain_code);
    if (!lsb) throw std::invalid_argument("true_calibration: no such gain code for this chip");
    per_ut = *lsb / 100;
  } else if (const auto factor = conversion_factor(Unit::microtesla, units)) {
    per_ut = *factor;
  } else {
    throw std::invalid_argument("true_calibration: units must be counts or physical");
  }
  // m = per_ut (F S u + h)  =>  u = (per_ut F S)^-1 (m - per_ut h).
  TrueCalibration out;
  double s_inverse[3][3];
  invert(truth.soft_iron, s_inverse);
  const double scale = per_ut * truth.field_ut;
  for (std::size_t r = 0; r < 3; ++r) {
    for (std::size_t c = 0; c < 3; ++c) out.K[r][c] = s_inverse[r][c] / scale;
    out.b[r] = truth.hard_iron_ut[r] * per_ut;
  }
  // The mean semi-axis, det(K)^(-1/3), as the fit defines field_radius.
  out.field_radius = scale * std::cbrt(std::abs(determinant(truth.soft_iron)));
  return out;
}

struct BridgeSimulator::State {
  SimOptions options;
  std::mt19937_64 rng;
  std::normal_distribution<double> gauss{0.0, 1.0};
  std::uniform_real_distribution<double> uniform{0.0, 1.0};
  Vec3 axis{};          // cap axis, unit
  double cos_cap = -1;  // cosine of the cap half-angle
  Vec3 u{};             // field direction in device axes, unit
  Vec3 omega{};         // angular velocity, rad/frame
  std::uint16_t sequence = 0;
  std::uint64_t emitted = 0;
  const SimOptions initial;  // what a reset command goes back to
  bool streaming = true;

  explicit State(const SimOptions& o) : options(o), rng(o.seed), initial(o) {
    axis = normalized({o.cap_axis[0], o.cap_axis[1], o.cap_axis[2]});
    cos_cap = std::cos(o.cap_deg * kPi / 180.0);
    u = random_start();
  }

  Vec3 random_unit() {
    for (;;) {
      const Vec3 v{gauss(rng), gauss(rng), gauss(rng)};
      const double n2 = dot(v, v);
      if (n2 > 1e-12) return normalized(v);
    }
  }

  Vec3 random_start() {
    for (;;) {  // rejection sampling inside the cap; terminates since the cap has area > 0
      const Vec3 v = random_unit();
      if (dot(v, axis) >= cos_cap || options.cap_deg >= 180) return v;
      // For narrow caps, pull a random point towards the axis instead of waiting.
      if (options.cap_deg < 30) return axis;
    }
  }

  void turn() {
    // Ornstein-Uhlenbeck angular velocity: correlation over ~1/(1-a) = 50 frames, stationary RMS
    // speed turn_deg_per_frame.
    constexpr double a = 0.98;
    const double rms = options.turn_deg_per_frame * kPi / 180.0;
    const double sigma = rms / std::sqrt(3.0);
    const double step = sigma * std::sqrt(1 - a * a);
    for (double& w : omega) w = a * w + step * gauss(rng);
    const Vec3 du = cross(omega, u);
    u = normalized({u[0] + du[0], u[1] + du[1], u[2] + du[2]});
    if (options.cap_deg < 180 && dot(u, axis) < cos_cap) {
      // Hit the rim of the cap: put u back on it and turn the hand around.
      const double along = dot(u, axis);
      Vec3 perp{u[0] - along * axis[0], u[1] - along * axis[1], u[2] - along * axis[2]};
      const double perp_norm = std::sqrt(dot(perp, perp));
      const double sin_cap = std::sqrt(std::max(0.0, 1 - cos_cap * cos_cap));
      if (perp_norm > 1e-12) {
        for (std::size_t k = 0; k < 3; ++k)
          u[k] = cos_cap * axis[k] + sin_cap * perp[k] / perp_norm;
      } else {
        u = axis;
      }
      for (double& w : omega) w = -w;
    }
  }

  Vec3 reading() {
    // Counts per uT at the current gain (1 G = 100 uT): a gain change mid-session changes the
    // counts, never the field.
    const double counts_per_ut = *protocol::lsb_per_gauss(options.chip, options.gain_code) / 100;
    const Truth& t = options.truth;
    Vec3 m{};
    for (std::size_t r = 0; r < 3; ++r) {
      const double field_ut = t.field_ut * (t.soft_iron[r][0] * u[0] + t.soft_iron[r][1] * u[1] +
                                            t.soft_iron[r][2] * u[2]);
      m[r] = (field_ut + t.hard_iron_ut[r]) * counts_per_ut + options.noise_counts * gauss(rng);
    }
    if (options.stuck_axis >= 0) m[static_cast<std::size_t>(options.stuck_axis)] = kStuckCounts;
    return m;
  }

  std::size_t pick(std::size_t n) {  // uniform in [0, n)
    return std::uniform_int_distribution<std::size_t>(0, n - 1)(rng);
  }
  bool chance(double p) { return p > 0 && uniform(rng) < p; }
  std::uint8_t random_byte() { return static_cast<std::uint8_t>(pick(256)); }
};

BridgeSimulator::BridgeSimulator(const SimOptions& options) {
  validate(options);
  state_ = std::make_shared<State>(options);
}

std::uint64_t BridgeSimulator::frames_emitted() const {
  return state_->emitted;
}
const SimOptions& BridgeSimulator::options() const {
  return state_->options;
}

bool BridgeSimulator::streaming() const {
  return state_->streaming;
}

void BridgeSimulator::command(const protocol::CommandFrame& frame, std::vector<std::uint8_t>& out) {
  State& s = *state_;
  SimOptions& o = s.options;
  // A sketch printing text lines has no command protocol (only the binary firmware has): it
  // reads nothing and answers nothing.
  if (o.format != protocol::Format::binary) return;
  const std::uint8_t chip = protocol::chip_id(o.chip);
  std::uint8_t payload[MAGCAL_ACK_MAX_PAYLOAD] = {};
  std::size_t payload_size = 0;
  std::uint8_t status = MAGCAL_ACK_OK;
  auto args_are = [&](std::size_t n) { return frame.arg_count == n; };
  // A frame whose CRC failed is not carried out: its code may be anything.
  switch (frame.crc_ok ? frame.command : 0) {
    case 0:
      status = frame.crc_ok ? MAGCAL_NAK_UNKNOWN_COMMAND : MAGCAL_NAK_BAD_CRC;
      break;
    case MAGCAL_CMD_IDENTIFY:
      if (!args_are(0)) {
        status = MAGCAL_NAK_MALFORMED;
        break;
      }
      payload[0] = 1;  // the command set of firmware 1.0
      payload[1] = 0;
      payload[2] = chip;
      if (o.chip == protocol::Chip::hmc5883l) {
        payload[3] = 'H';
        payload[4] = '4';
        payload[5] = '3';
      } else {
        payload[3] = 0xFF;
      }
      payload[6] = static_cast<std::uint8_t>(std::clamp(std::lround(o.rate_hz), 0L, 255L));
      payload[7] = o.gain_code;
      payload[8] = s.streaming ? MAGCAL_IDENTIFY_FLAG_STREAMING : 0;
      payload_size = MAGCAL_IDENTIFY_PAYLOAD;
      break;
    case MAGCAL_CMD_SET_RATE:
    case MAGCAL_CMD_SET_RANGE: {
      if (!args_are(1)) {
        status = MAGCAL_NAK_MALFORMED;
        break;
      }
      const std::uint8_t value = frame.args[0];
      const bool rate = frame.command == MAGCAL_CMD_SET_RATE;
      if (rate ? !magcal_rate_supported(chip, value) : !magcal_gain_supported(chip, value)) {
        status = MAGCAL_NAK_UNSUPPORTED_VALUE;
        break;
      }
      if (rate) {
        o.rate_hz = value;
      } else {
        o.gain_code = value;
      }
      payload[0] = value;
      payload_size = 1;
      break;
    }
    case MAGCAL_CMD_STREAM:
      if (!args_are(1)) {
        status = MAGCAL_NAK_MALFORMED;
      } else if (frame.args[0] > 1) {
        status = MAGCAL_NAK_UNSUPPORTED_VALUE;
      } else {
        s.streaming = frame.args[0] == 1;
        payload[0] = frame.args[0];
        payload_size = 1;
      }
      break;
    case MAGCAL_CMD_SELF_TEST: {
      if (!args_are(0)) {
        status = MAGCAL_NAK_MALFORMED;
        break;
      }
      if (o.chip != protocol::Chip::hmc5883l) {
        status = MAGCAL_NAK_NOT_SUPPORTED;  // the QMC5883L has no bias straps
        break;
      }
      // The HMC5883L's bias field (datasheet, "Self Test Operation"): 1.16 Ga on X and Y,
      // 1.08 Ga on Z, read at gain 5; the chip subtracts the ambient field.
      const double lsb = *protocol::lsb_per_gauss(o.chip, MAGCAL_HMC5883L_SELF_TEST_GAIN);
      constexpr double kBiasGauss[3] = {1.16, 1.16, 1.08};
      payload[0] = MAGCAL_HMC5883L_SELF_TEST_GAIN;
      for (std::size_t bias = 0; bias < 2; ++bias) {
        for (std::size_t axis = 0; axis < 3; ++axis) {
          const double sign = bias == 0 ? 1.0 : -1.0;
          double counts = std::round(sign * kBiasGauss[axis] * lsb + 2 * s.gauss(s.rng));
          if (static_cast<int>(axis) == o.stuck_axis) counts = kStuckCounts;
          magcal_put_i16_be(payload + 1 + 6 * bias + 2 * axis, static_cast<std::int16_t>(counts));
        }
      }
      payload_size = MAGCAL_SELF_TEST_PAYLOAD;
      break;
    }
    case MAGCAL_CMD_RESET:
      if (!args_are(0)) {
        status = MAGCAL_NAK_MALFORMED;
        break;
      }
      o.rate_hz = s.initial.rate_hz;
      o.gain_code = s.initial.gain_code;
      s.streaming = true;
      break;
    default:
      status = MAGCAL_NAK_UNKNOWN_COMMAND;
  }
  std::uint8_t ack[MAGCAL_ACK_MAX_SIZE];
  const std::size_t n =
      magcal_ack_encode(ack, frame.sequence, frame.command, status, payload, payload_size);
  out.insert(out.end(), ack, ack + n);
}

EmittedFrame BridgeSimulator::next_frame(std::vector<std::uint8_t>& out) {
  State& s = *state_;
  const SimOptions& o = s.options;
  const bool binary = o.format == protocol::Format::binary;
  const bool hmc = o.chip == protocol::Chip::hmc5883l;

  s.turn();
  const Vec3 m = s.reading();
  EmittedFrame frame;
  frame.sequence = s.sequence++;
  ++s.emitted;

  // The chip's integer counts, with its own out-of-range behaviour.
  std::array<int, 3> counts{};
  for (std::size_t k = 0; k < 3; ++k) {
    const double r = std::round(m[k]);
    if (hmc) {
      counts[k] = (r < kHmcMin || r > kHmcMax) ? MAGCAL_HMC5883L_OVERFLOW : static_cast<int>(r);
    } else {
      counts[k] = static_cast<int>(std::clamp(r, -32768.0, 32767.0));
    }
  }
  if (s.chance(o.faults.overflow) && o.format != protocol::Format::motioncal) {
    const std::size_t axis = s.pick(3);
    counts[axis] = hmc ? MAGCAL_HMC5883L_OVERFLOW : (s.chance(0.5) ? 32767 : -32768);
  }
  bool overflowed = false;
  for (int c : counts) {
    overflowed |= hmc ? c == MAGCAL_HMC5883L_OVERFLOW : (c == 32767 || c == -32768);
  }

  // Garbage between frames: random bytes for binary; for text, high-bit noise ending in CRLF
  // (random printable bytes could spell a valid line, and text carries no check to catch that).
  if (s.chance(o.faults.garbage)) {
    const std::size_t n = 1 + s.pick(64);
    for (std::size_t k = 0; k < n; ++k) {
      out.push_back(binary ? s.random_byte() : static_cast<std::uint8_t>(0x80 + s.pick(128)));
    }
    if (!binary) {
      out.push_back('\r');
      out.push_back('\n');
    }
  }

  std::vector<std::uint8_t> bytes;
  if (binary) {
    std::uint8_t registers[6];
    magcal_pack_registers(
        registers, protocol::chip_id(o.chip), static_cast<std::int16_t>(counts[0]),
        static_cast<std::int16_t>(counts[1]), static_cast<std::int16_t>(counts[2]));
    bytes.resize(MAGCAL_FRAME_SIZE);
    magcal_frame_encode(bytes.data(), frame.sequence, protocol::chip_id(o.chip), o.gain_code,
                        registers);
    frame.x = counts[0];
    frame.y = counts[1];
    frame.z = counts[2];
  } else {
    char line[128];
    int n = 0;
    if (o.format == protocol::Format::ascii) {
      n = std::snprintf(line, sizeof line, "%d,%d,%d\r\n", counts[0], counts[1], counts[2]);
      frame.x = counts[0];
      frame.y = counts[1];
      frame.z = counts[2];
    } else {
      // MotionCal sketches print the magnetometer as int(uT * 10): counts / (LSB/G) * 100 uT/G
      // * 10. The accelerometer reads 1 g on z (8192 per g), the gyro nothing.
      const double lsb_per_g = protocol::lsb_per_gauss(o.chip, o.gain_code).value_or(1090);
      std::array<long, 3> tenth_ut{};
      for (std::size_t k = 0; k < 3; ++k) tenth_ut[k] = std::lround(m[k] * 1000.0 / lsb_per_g);
      n = std::snprintf(line, sizeof line, "Raw:0,0,8192,0,0,0,%ld,%ld,%ld\r\n", tenth_ut[0],
                        tenth_ut[1], tenth_ut[2]);
      frame.x = static_cast<double>(tenth_ut[0]);
      frame.y = static_cast<double>(tenth_ut[1]);
      frame.z = static_cast<double>(tenth_ut[2]);
      overflowed = false;  // no overflow marker survives the conversion to uT
    }
    bytes.assign(line, line + n);
  }

  bool damaged = false;
  if (s.chance(o.faults.corrupt)) {
    damaged = true;
    if (binary) {
      bytes[s.pick(bytes.size())] ^= static_cast<std::uint8_t>(1 + s.pick(255));
    } else {  // a UART error in the line: a high-bit byte instead of a character
      bytes[s.pick(bytes.size() - 2)] = static_cast<std::uint8_t>(0x80 + s.pick(128));
    }
  }
  if (s.chance(o.faults.drop)) {
    damaged = true;
    if (binary) {
      bytes.resize(1 + s.pick(bytes.size() - 1));
    } else {
      // Cut short, then a break (reads 0x00) and a new line: text has no check, so a cut that
      // left "12,-5,3" would be a wrong but valid line; the break is what a UART would show.
      bytes.resize(s.pick(bytes.size() - 2));
      bytes.push_back(0x00);
      bytes.push_back('\r');
      bytes.push_back('\n');
    }
  }
  frame.intact = !damaged && !overflowed;
  out.insert(out.end(), bytes.begin(), bytes.end());
  return frame;
}

}  // namespace magcal::sim
