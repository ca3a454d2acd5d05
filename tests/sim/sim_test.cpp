// BridgeSimulator and its option parsing, through the real decoders.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>

#include "magcal/protocol/decoder.hpp"
#include "magcal/sim/option_table.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::sim {
namespace {

using protocol::Chip;
using protocol::Format;

struct SimRun {
  std::vector<std::uint8_t> bytes;
  std::vector<EmittedFrame> frames;
};

SimRun simulate(const SimOptions& options, int frames) {
  BridgeSimulator simulator(options);
  SimRun run;
  for (int i = 0; i < frames; ++i) run.frames.push_back(simulator.next_frame(run.bytes));
  EXPECT_EQ(simulator.frames_emitted(), static_cast<std::uint64_t>(frames));
  return run;
}

std::vector<protocol::Sample> decode(const SimOptions& options, const SimRun& run) {
  protocol::DecoderOptions d;
  d.format = options.format;
  d.chip = options.chip;
  auto decoder = protocol::make_decoder(d);
  std::vector<protocol::Sample> out;
  decoder->feed(run.bytes.data(), run.bytes.size(), out);
  return out;
}

// C = K (m - b) for the options' truth, in counts at their chip and gain: the calibrated direction
// of a reading.
std::array<double, 3> calibrated(const SimOptions& o, const EmittedFrame& f) {
  const TrueCalibration truth = true_calibration(o.truth, o.chip, o.gain_code, Unit::counts);
  const double d[3] = {f.x - truth.b[0], f.y - truth.b[1], f.z - truth.b[2]};
  std::array<double, 3> c{};
  for (std::size_t r = 0; r < 3; ++r) {
    c[r] = truth.K[r][0] * d[0] + truth.K[r][1] * d[1] + truth.K[r][2] * d[2];
  }
  return c;
}

double norm(const std::array<double, 3>& v) {
  return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

double angle_deg(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  const double c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm(a) * norm(b));
  return std::acos(std::clamp(c, -1.0, 1.0)) * 180.0 / 3.14159265358979323846;
}

TEST(BridgeSimulator, SameSeedSameBytesOtherSeedOtherBytes) {
  SimOptions o;
  o.faults = parse_faults("corrupt=0.1,garbage=0.1,drop=0.1,overflow=0.1");
  const SimRun a = simulate(o, 500), b = simulate(o, 500);
  EXPECT_EQ(a.bytes, b.bytes);
  o.seed = 2;
  EXPECT_NE(simulate(o, 500).bytes, a.bytes);
}

TEST(BridgeSimulator, NoiselessReadingsCalibrateOntoTheUnitSphere) {
  SimOptions o;
  o.noise_counts = 0;
  const SimRun run = simulate(o, 5000);
  for (const EmittedFrame& f : run.frames) {
    // Rounding to whole counts moves a reading by <= 0.87 counts of a ~520-count field.
    EXPECT_NEAR(norm(calibrated(o, f)), 1.0, 0.005);
  }
}

// The datasheets' sensitivities, written here rather than taken from protocol's table:
// HMC5883L CRB gain 1 = 1090 LSB/G, gain 5 = 390 LSB/G; QMC5883L RNG 2 G = 12000 LSB/G,
// 8 G = 3000 LSB/G. An isotropic device without hard iron reads |m| = field * LSB/G.
TEST(BridgeSimulator, TheFieldIsPhysicalOnEveryChipAndGain) {
  struct Case {
    Chip chip;
    std::uint8_t gain_code;
    double lsb_per_gauss;
  };
  for (const Case& c : {Case{Chip::hmc5883l, 1, 1090}, Case{Chip::hmc5883l, 5, 390},
                        Case{Chip::qmc5883l, 0, 12000}, Case{Chip::qmc5883l, 1, 3000}}) {
    for (double field_ut : {48.0, 25.0, 65.0}) {
      SCOPED_TRACE(std::string(protocol::to_string(c.chip)) + " gain " +
                   std::to_string(c.gain_code) + " " + std::to_string(field_ut) + " uT");
      SimOptions o = parse_sim_spec("noise=0,field=" + std::to_string(field_ut));
      o.chip = c.chip;
      o.gain_code = c.gain_code;
      o.truth.soft_iron[0][1] = o.truth.soft_iron[0][2] = o.truth.soft_iron[1][2] = 0;
      o.truth.soft_iron[0][0] = o.truth.soft_iron[1][1] = o.truth.soft_iron[2][2] = 1;
      for (double& h : o.truth.hard_iron_ut) h = 0;
      const double expected_counts = field_ut / 100 * c.lsb_per_gauss;  // 1 G = 100 uT
      const SimRun run = simulate(o, 500);
      for (const EmittedFrame& f : run.frames) {
        EXPECT_NEAR(std::sqrt(f.x * f.x + f.y * f.y + f.z * f.z), expected_counts, 0.87);
      }
      const TrueCalibration truth = true_calibration(o.truth, o.chip, o.gain_code, Unit::counts);
      EXPECT_NEAR(truth.field_radius, expected_counts, 1e-9 * expected_counts);
      EXPECT_NEAR(true_calibration(o.truth, o.chip, o.gain_code, Unit::microtesla).field_radius,
                  field_ut, 1e-12 * field_ut);
    }
  }
}

// The default device's ellipsoid is the thesis's shape in a 48 uT field: its mean semi-axis, the
// fit's field_radius, is 48 uT on either chip, and its hard iron is the same field in uT.
TEST(BridgeSimulator, TheDefaultTruthIsAnEarthLikeFieldOnBothChips) {
  for (Chip chip : {Chip::hmc5883l, Chip::qmc5883l}) {
    SimOptions o;
    o.chip = chip;
    o.gain_code = chip == Chip::hmc5883l ? 1 : 0;  // each chip's power-on gain
    const TrueCalibration in_ut = true_calibration(o.truth, chip, o.gain_code, Unit::microtesla);
    EXPECT_NEAR(in_ut.field_radius, 48, 0.01);
    EXPECT_EQ(in_ut.b[1], o.truth.hard_iron_ut[1]);
    const TrueCalibration in_gauss = true_calibration(o.truth, chip, o.gain_code, Unit::gauss);
    EXPECT_NEAR(in_gauss.field_radius, 0.48, 1e-4);
  }
  EXPECT_THROW(true_calibration(Truth{}, Chip::qmc5883l, 2, Unit::counts), std::invalid_argument);
  EXPECT_THROW(true_calibration(Truth{}, Chip::hmc5883l, 1, Unit::unknown), std::invalid_argument);
}

TEST(BridgeSimulator, FullSphereIsCoveredAndTheTurnIsSmooth) {
  SimOptions o;
  o.noise_counts = 0;
  const SimRun run = simulate(o, 20000);
  const std::array<std::array<double, 3>, 6> poles = {
      {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}}};
  for (const auto& pole : poles) {
    double closest = 180;
    for (const EmittedFrame& f : run.frames) {
      closest = std::min(closest, angle_deg(calibrated(o, f), pole));
    }
    EXPECT_LT(closest, 15.0);
  }
  // A hand turns smoothly: the mean step is near the configured 3 degrees per frame.
  double total = 0;
  for (std::size_t i = 1; i < run.frames.size(); ++i) {
    total += angle_deg(calibrated(o, run.frames[i]), calibrated(o, run.frames[i - 1]));
  }
  const double mean_step = total / static_cast<double>(run.frames.size() - 1);
  EXPECT_GT(mean_step, 1.0);
  EXPECT_LT(mean_step, 5.0);
}

TEST(BridgeSimulator, CapKeepsDirectionsNearItsAxis) {
  SimOptions o = parse_sim_spec("cap=30,cap-axis=1:1:0,noise=0");
  const SimRun run = simulate(o, 10000);
  const std::array<double, 3> axis = {1, 1, 0};
  double widest = 0;
  for (const EmittedFrame& f : run.frames) {
    const double a = angle_deg(calibrated(o, f), axis);
    widest = std::max(widest, a);
    EXPECT_LE(a, 30.0 + 0.5);  // + rounding to whole counts
  }
  EXPECT_GT(widest, 25.0);  // the hand reaches the rim
}

TEST(BridgeSimulator, DecodedFramesAreExactlyTheIntactOnes) {
  for (Format format : {Format::binary, Format::ascii, Format::motioncal}) {
    for (Chip chip : {Chip::hmc5883l, Chip::qmc5883l}) {
      for (const char* faults : {"corrupt=0.2", "garbage=0.2", "drop=0.2", "overflow=0.2",
                                 "corrupt=0.05,garbage=0.05,drop=0.05,overflow=0.05"}) {
        SCOPED_TRACE(std::string(protocol::to_string(format)) + " " + protocol::to_string(chip) +
                     " " + faults);
        SimOptions o;
        o.format = format;
        o.chip = chip;
        o.gain_code = chip == Chip::qmc5883l ? 0 : 1;
        o.faults = parse_faults(faults);
        const SimRun run = simulate(o, 3000);
        std::vector<EmittedFrame> intact;
        for (const EmittedFrame& f : run.frames) {
          if (f.intact) intact.push_back(f);
        }
        const auto decoded = decode(o, run);
        ASSERT_EQ(decoded.size(), intact.size());
        for (std::size_t i = 0; i < intact.size(); ++i) {
          ASSERT_EQ(decoded[i].x, intact[i].x);
          ASSERT_EQ(decoded[i].y, intact[i].y);
          ASSERT_EQ(decoded[i].z, intact[i].z);
          if (format == Format::binary) {
            ASSERT_EQ(decoded[i].sequence, intact[i].sequence);
          }
        }
      }
    }
  }
}

TEST(BridgeSimulator, BinaryFramesCarryTheGain) {
  SimOptions o = parse_sim_spec("gain=5,noise=0");
  const SimRun run = simulate(o, 10);
  ASSERT_GE(run.bytes.size(), 16u);
  EXPECT_EQ(run.bytes[7], 5);  // frame.h: the gain code at offset 7
  protocol::DecoderOptions d;
  d.format = Format::binary;
  d.units = protocol::Units::microtesla;
  auto decoder = protocol::make_decoder(d);
  std::vector<protocol::Sample> out;
  decoder->feed(run.bytes.data(), run.bytes.size(), out);
  ASSERT_EQ(out.size(), 10u);
  EXPECT_DOUBLE_EQ(out[0].x, run.frames[0].x * 100.0 / 390);  // gain 5: 390 LSB/gauss
}

TEST(SimSpec, ParsesEveryKey) {
  const SimOptions o = parse_sim_spec(
      "rate=160,noise=2,cap=60,cap-axis=0:1:0,corrupt=0.05,garbage=0.01,drop=0.02,overflow=0.03,"
      "format=ascii,chip=qmc5883l,gain=1,count=10,seed=7,turn=5");
  EXPECT_EQ(o.rate_hz, 160);
  EXPECT_EQ(o.noise_counts, 2);
  EXPECT_EQ(o.cap_deg, 60);
  EXPECT_EQ(o.cap_axis[1], 1);
  EXPECT_EQ(o.faults.corrupt, 0.05);
  EXPECT_EQ(o.faults.garbage, 0.01);
  EXPECT_EQ(o.faults.drop, 0.02);
  EXPECT_EQ(o.faults.overflow, 0.03);
  EXPECT_EQ(o.format, Format::ascii);
  EXPECT_EQ(o.chip, Chip::qmc5883l);
  EXPECT_EQ(o.gain_code, 1);
  EXPECT_EQ(o.count, 10u);
  EXPECT_EQ(o.seed, 7u);
  EXPECT_EQ(o.turn_deg_per_frame, 5);
  for (const char* empty : {"", "sim", "sim:"}) {
    const SimOptions d = parse_sim_spec(empty);
    EXPECT_EQ(d.rate_hz, 75);
    EXPECT_EQ(d.format, Format::binary);
    EXPECT_FALSE(d.count.has_value());
  }
  EXPECT_EQ(parse_sim_spec("sim:rate=10").rate_hz, 10);
}

TEST(SimSpec, BadKeysAndValuesAreClearErrors) {
  const std::vector<std::pair<const char*, const char*>> cases = {
      {"rate=abc", "rate"},
      {"rate=-1", "rate"},
      {"foo=1", "unknown key 'foo'"},
      {"corrupt=1.5", "corrupt"},
      {"cap=0", "cap"},
      {"cap=200", "cap"},
      {"format=auto", "format"},
      {"chip=lsm303", "chip"},
      {"gain=8", "gain"},
      {"cap-axis=0:0:0", "cap-axis"},
      {"cap-axis=1:2", "cap-axis"},
      {"noise=-1", "noise"},
      {"rate", "key=value"},
      {"count=-3", "count"},
      {"seed=1.5", "seed"},
      {"turn=0", "turn"},
      {"truth=/nonexistent/truth.json", "truth"},
      {"noise=nan", "noise"},
      {"rate=1e999", "rate"},
      {"chip=qmc5883l,chip=hmc5883l", "key 'chip' is given twice"},
      {"cap_axis=1:0:0,cap-axis=0:0:1", "key 'cap-axis' is given twice"},
  };
  for (const auto& [spec, mention] : cases) {
    SCOPED_TRACE(spec);
    try {
      parse_sim_spec(spec);
      ADD_FAILURE() << "accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(mention), std::string::npos) << e.what();
    }
  }
}

TEST(SimSpec, TruthJson) {
  const Truth t = parse_truth_json(
      R"({"field_ut": 30, "soft_iron": [[1, 0, 0], [0, 2, 0], [0, 0, 3]], "hard_iron_ut": [1, 2, 3]})");
  EXPECT_EQ(t.field_ut, 30);
  EXPECT_EQ(t.soft_iron[1][1], 2);
  EXPECT_EQ(t.hard_iron_ut[2], 3);
  // A key left out keeps the default.
  const Truth only_field = parse_truth_json(R"({"field_ut": 60})");
  EXPECT_EQ(only_field.hard_iron_ut[1], Truth{}.hard_iron_ut[1]);
  EXPECT_EQ(only_field.soft_iron[0][2], Truth{}.soft_iron[0][2]);
  for (const char* bad :
       {R"({"soft_iron": [[1,0,0],[0,1,0],[0,0,0]]})",  // singular
        R"({"soft_iron": [[1,0,0],[0,1,0]]})", R"({"hard_iron_ut": [0,0]})",
        R"({"soft_iron": [[1,0,0],[0,"x",0],[0,0,1]]})", R"({"field_ut": 0})",
        R"({"field_ut": -48})", R"({"field_ut": "48"})",
        // The old form in counts: a different field on every chip and gain.
        R"({"K": [[0.01, 0, 0], [0, 0.02, 0], [0, 0, 0.03]], "b": [1, 2, 3]})", "not json", "[]"}) {
    SCOPED_TRACE(bad);
    EXPECT_THROW(parse_truth_json(bad), std::invalid_argument);
  }
}

TEST(SimSpec, FieldOptionSetsTheFieldStrength) {
  EXPECT_EQ(parse_sim_spec("field=25.5").truth.field_ut, 25.5);
  EXPECT_EQ(parse_sim_spec("sim").truth.field_ut, 48);
  for (const char* bad : {"field=0", "field=-3", "field=x", "field=inf"}) {
    SCOPED_TRACE(bad);
    try {
      parse_sim_spec(bad);
      ADD_FAILURE() << "accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("field"), std::string::npos) << e.what();
    }
  }
}

TEST(SimSpec, FaultsList) {
  const Faults f = parse_faults("corrupt=0.5,overflow=1");
  EXPECT_EQ(f.corrupt, 0.5);
  EXPECT_EQ(f.overflow, 1);
  EXPECT_EQ(f.garbage, 0);
  EXPECT_THROW(parse_faults("noise=1"), std::invalid_argument);
  EXPECT_THROW(parse_faults("drop=-0.1"), std::invalid_argument);
}

// Every option a SimOptions holds, as text, so two option sets compare field by field.
std::string describe(const SimOptions& o) {
  std::ostringstream s;
  s.precision(17);
  s << protocol::to_string(o.format) << ' ' << protocol::to_string(o.chip) << ' ' << o.rate_hz
    << ' ' << (o.count ? std::to_string(*o.count) : "-") << ' ' << o.seed << ' ' << o.noise_counts
    << ' ' << o.truth.field_ut << ' ' << o.cap_deg << ' ' << o.cap_axis[0] << ':' << o.cap_axis[1]
    << ':' << o.cap_axis[2] << ' ' << o.faults.corrupt << ' ' << o.faults.garbage << ' '
    << o.faults.drop << ' ' << o.faults.overflow << ' ' << int{o.gain_code} << ' '
    << o.turn_deg_per_frame << ' ' << o.stuck_axis;
  return s.str();
}

TEST(SimOptionTable, EveryDefaultItShowsIsTheDefault) {
  // A row's "(default: ...)" is written by hand beside SimOptions' member default: given back
  // through its own setter, it must leave the options as they were. Rows whose default is a
  // description ("until interrupted", "the thesis's shape") are refused by the setter or by
  // finish() (no such truth file); rate and gain name each chip's (kChipDefaults, below).
  const std::string defaults = describe(SimOptions{});
  int checked = 0;
  for (const auto& row : sim_option_table()) {
    if (row.default_text.empty()) continue;
    SCOPED_TRACE(std::string(row.name));
    SimSettings settings;
    SimOptions given;
    try {
      row.set(settings, std::string(row.default_text));
      given = finish(settings);
    } catch (const std::invalid_argument&) {
      continue;
    }
    EXPECT_EQ(describe(given), defaults);
    ++checked;
  }
  EXPECT_GE(checked, 9);  // format, chip, seed, noise, cap-axis, turn, 4 faults
}

TEST(SimOptionTable, EachChipStartsAtARateAndRangeItHas) {
  // The spec's chip alone sets the bridge's defaults for it, so identify never reports a rate
  // or range the chip's own tables (command.h) lack; a given rate or gain still wins.
  for (const ChipDefaults& row : kChipDefaults) {
    const std::string chip = protocol::to_string(row.chip);
    SCOPED_TRACE(chip);
    const SimOptions o = parse_sim_spec("chip=" + chip);
    EXPECT_EQ(o.rate_hz, row.rate_hz);
    EXPECT_EQ(o.gain_code, row.gain_code);
    const std::uint8_t id = protocol::chip_id(row.chip);
    EXPECT_TRUE(magcal_rate_supported(id, static_cast<unsigned>(o.rate_hz)));
    EXPECT_TRUE(magcal_gain_supported(id, o.gain_code));
  }
  EXPECT_EQ(parse_sim_spec("chip=qmc5883l").rate_hz, 50);
  EXPECT_EQ(parse_sim_spec("rate=200,chip=qmc5883l,gain=1").rate_hz, 200);
  EXPECT_EQ(parse_sim_spec("rate=200,chip=qmc5883l,gain=1").gain_code, 1);
}

TEST(SimOptionTable, TheSpecSaysWhetherItNamedTheChipElseTheGivenOneIsSimulated) {
  // The daemon's --chip is the fallback; a spec naming a chip (even the same one) is the
  // operator's word, so magcald records its chip as configured.
  const SimSpec fallback = parse_sim_spec("sim:rate=10", protocol::Chip::qmc5883l);
  EXPECT_FALSE(fallback.names_chip);
  EXPECT_EQ(fallback.options.chip, protocol::Chip::qmc5883l);
  EXPECT_EQ(fallback.options.gain_code, 0);  // the fallback chip's own default range
  const SimSpec named = parse_sim_spec("sim:chip=hmc5883l", protocol::Chip::qmc5883l);
  EXPECT_TRUE(named.names_chip);
  EXPECT_EQ(named.options.chip, protocol::Chip::hmc5883l);
  EXPECT_EQ(named.options.rate_hz, 75);
  EXPECT_TRUE(parse_sim_spec("chip=qmc5883l", protocol::Chip::qmc5883l).names_chip);
  EXPECT_FALSE(parse_sim_spec("sim", protocol::Chip::hmc5883l).names_chip);
}

TEST(SimOptionTable, TheSpecTakesEveryRowOfTheTable) {
  // One value per row that differs from the default; each key of the table works in a spec.
  const std::map<std::string, std::string> values = {{"format", "ascii"},
                                                     {"chip", "qmc5883l"},
                                                     {"gain", "0"},
                                                     {"rate", "10"},
                                                     {"count", "5"},
                                                     {"seed", "3"},
                                                     {"noise", "1"},
                                                     {"field", "30"},
                                                     {"cap", "40"},
                                                     {"cap-axis", "1:0:0"},
                                                     {"turn", "4"},
                                                     {"stuck", "y"},
                                                     {"corrupt", "0.1"},
                                                     {"garbage", "0.2"},
                                                     {"drop", "0.3"},
                                                     {"overflow", "0.4"},
                                                     {"truth", "/nonexistent/truth.json"}};
  const std::string defaults = describe(SimOptions{});
  for (const auto& row : sim_option_table()) {
    const std::string key(row.name);
    SCOPED_TRACE(key);
    ASSERT_EQ(values.count(key), 1u) << "a new row needs a value here";
    if (key == "truth") {
      // Read when the spec is finished: the missing file is the error, named.
      EXPECT_THROW(parse_sim_spec(key + "=" + values.at(key)), std::invalid_argument);
      continue;
    }
    EXPECT_NE(describe(parse_sim_spec(key + "=" + values.at(key))), defaults);
  }
}

TEST(SimOptionTable, CapAxisTakesColonsOrCommas) {
  SimSettings colons, commas;
  const auto& table = sim_option_table();
  const auto row =
      std::find_if(table.begin(), table.end(), [](const auto& r) { return r.name == "cap-axis"; });
  ASSERT_NE(row, table.end());
  row->set(colons, "1:-2:0.5");
  row->set(commas, "1,-2,0.5");
  EXPECT_EQ(describe(finish(colons)), describe(finish(commas)));
  EXPECT_EQ(colons.options.cap_axis[1], -2);
  for (const char* bad : {"1:2", "1,2", "1:2:3:4", "1:x:3", "1,2:3"}) {
    SCOPED_TRACE(bad);
    SimSettings s;
    EXPECT_THROW(row->set(s, bad), std::invalid_argument);
  }
}

TEST(BridgeSimulator, RejectsAutomaticFormat) {
  SimOptions o;
  o.format = Format::automatic;
  EXPECT_THROW(BridgeSimulator{o}, std::invalid_argument);
}

}  // namespace
}  // namespace magcal::sim
