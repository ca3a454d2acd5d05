// A bridge with a magnetometer inside a device turned by hand: produces the bytes a real bridge
// would send, in any format, with optional faults. No I/O: `magcal-sim` and the daemon's
// `--device sim` write its bytes to a tty/pty/file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "magcal/protocol/command.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/units.hpp"

namespace magcal::sim {

// The device's magnetic truth in physical units. The chip reads m = S (field_ut u) + hard_iron_ut
// in uT for a unit field direction u in device axes, plus noise, converted to counts by its
// datasheet sensitivity at the current gain (protocol::lsb_per_gauss; 1 G = 100 uT). So the same
// truth reads the same field on either chip and at every gain, as a real sensor does.
struct Truth {
  // |B| of the field the device is turned in, uT. 48 uT: a mid-latitude Earth field (Earth's is
  // 22-67 uT; the WMM gives about 48 uT in central Europe).
  double field_ut = 48;
  // Soft iron S (dimensionless). Default: the thesis sensor's ellipsoid shape, its K_m^-1 scaled
  // to det S = 1, so the ellipsoid's mean semi-axis (the fit's field_radius) is field_ut.
  double soft_iron[3][3] = {{1.0500, -0.0066, -0.1181}, {0, 1.0604, 0.0251}, {0, 0, 0.8981}};
  // Hard iron, uT. Default: the thesis's b_m in the same scale (b_m / 233.4 counts * 48 uT), so
  // the default device is the thesis's ellipsoid in an Earth-like field.
  double hard_iron_ut[3] = {-13.0, -43.1, -7.9};
};

// The calibration that undoes a truth, in magcal's model C = K (m - b): for a noiseless reading m
// in `units`, C is the field's unit direction u. field_radius is the ellipsoid's mean semi-axis
// in `units` (what a fit's field_radius estimates). Counts are at `chip` and `gain_code`.
struct TrueCalibration {
  double K[3][3] = {};
  double b[3] = {};
  double field_radius = 0;
};
TrueCalibration true_calibration(const Truth& truth, protocol::Chip chip, std::uint8_t gain_code,
                                 Unit units);

struct Faults {
  double corrupt = 0;   // probability a frame has a corrupted byte
  double garbage = 0;   // probability of a burst of random bytes before a frame
  double drop = 0;      // probability a frame is cut short
  double overflow = 0;  // probability a reading has an axis in overflow
};

struct SimOptions {
  protocol::Format format = protocol::Format::binary;  // automatic is not allowed here
  protocol::Chip chip = protocol::Chip::hmc5883l;
  double rate_hz = 75;                 // HMC5883L default output rate; 0 = as fast as possible
  std::optional<std::uint64_t> count;  // frames to emit; nullopt = forever
  std::uint64_t seed = 1;
  double noise_counts = 3.6;  // Gaussian sensor noise sigma, counts (the ADC's, whatever the field)
  Truth truth;
  double cap_deg = 180;  // half-angle of the cap of directions visited; 180 = full sphere
  double cap_axis[3] = {0, 0, 1};
  Faults faults;
  std::uint8_t gain_code = 1;     // HMC5883L CRB GN (1 = 1090 LSB/G, the chip's default) or
                                  // QMC5883L RNG (0 = +-2 G); sent in every binary frame
  double turn_deg_per_frame = 3;  // RMS angular speed of the hand turning the device
  // A failing sensor: this axis (0 = x, 1 = y, 2 = z; -1 none) is stuck at kStuckCounts in
  // every reading and in the self-test, which therefore fails.
  int stuck_axis = -1;
};

inline constexpr int kStuckCounts = 17;

// What the bridge firmware sets a chip to at power-up and on reset (firmware/hmc5883-bridge:
// hmc5883l.h, qmc5883l.h), so a simulated chip starts at a rate and range it has.
struct ChipDefaults {
  protocol::Chip chip;
  double rate_hz;
  std::uint8_t gain_code;
};
inline constexpr ChipDefaults kChipDefaults[] = {
    {protocol::Chip::hmc5883l, 75, 1},  // 75 Hz, CRB GN 1: +-1.3 Ga, the chip's default
    {protocol::Chip::qmc5883l, 50, 0},  // 50 Hz ODR, CR1 RNG 0: +-2 G
};
const ChipDefaults& chip_defaults(protocol::Chip chip);

// Parses "corrupt=P,garbage=P,drop=P,overflow=P" (any subset; magcal-sim --faults), through
// the fault rows of sim_option_table (option_table.hpp). Throws std::invalid_argument on a bad
// key or a probability outside [0, 1].
Faults parse_faults(const std::string& spec);

// Parses {"field_ut": F, "soft_iron": [[s00,s01,s02],[s10,s11,s12],[s20,s21,s22]],
// "hard_iron_ut": [h0,h1,h2]}; a key left out keeps Truth's default.
// Throws std::invalid_argument when malformed, non-finite, field_ut <= 0 or S is singular.
Truth parse_truth_json(const std::string& json_text);
Truth load_truth_file(const std::string& path);  // reads the file, then parse_truth_json

// Throws std::invalid_argument naming the first option out of range (BridgeSimulator's
// constructor calls it).
void validate(const SimOptions& options);

// Parses the daemon's `--device sim:key=value,...` spec: the keys are the rows of
// sim_option_table (option_table.hpp), magcal-sim's long options, so `magcal-sim --help` lists
// them. An empty spec (or "sim") gives the defaults; a leading "sim:" is skipped. Example:
// "rate=160,noise=2,cap=60,cap-axis=0:0:1,corrupt=0.05,garbage=0.01,format=binary". Throws
// std::invalid_argument with a clear message on a bad key or value.
SimOptions parse_sim_spec(const std::string& spec);

// A spec read with the chip it falls back to, saying whether it named one: the daemon's --chip
// is the simulated chip unless the spec names another (a spec naming it is the operator's word).
struct SimSpec {
  SimOptions options;
  bool names_chip = false;
};
SimSpec parse_sim_spec(const std::string& spec, protocol::Chip default_chip);

// What one emitted frame carried.
struct EmittedFrame {
  double x = 0, y = 0, z = 0;  // the reading (device axes, counts; motioncal: its 0.1 uT integers)
  bool intact = true;          // false when a fault damaged it (it must not decode)
  std::uint16_t sequence = 0;  // the frame's sequence number (binary)
};

class BridgeSimulator {
 public:
  explicit BridgeSimulator(const SimOptions& options);
  // Appends the bytes of the next frame (with any injected faults) to `out`.
  EmittedFrame next_frame(std::vector<std::uint8_t>& out);
  std::uint64_t frames_emitted() const;
  const SimOptions& options() const;

  // Answers one command as the bridge firmware does (protocol/FORMAT.md), appending its ack or
  // NAK to `out`: set rate and set range change options().rate_hz and gain_code (a reading's
  // counts follow the gain: the field is the same, its sensitivity changes), stream pauses
  // next_frame's callers (streaming()), reset restores the options it was made with. A text
  // format (ascii, motioncal) answers nothing, as a sketch printing lines does.
  void command(const protocol::CommandFrame& frame, std::vector<std::uint8_t>& out);
  bool streaming() const;

 private:
  struct State;
  std::shared_ptr<State> state_;
};

}  // namespace magcal::sim
