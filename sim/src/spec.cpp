// Option parsing and validation for the simulator: the daemon's `--device sim:...` spec,
// magcal-sim's --faults, the --truth JSON file.
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include <nlohmann/json.hpp>

#include "magcal/sim/simulator.hpp"

namespace magcal::sim {
namespace {

[[noreturn]] void fail(const std::string& message) {
  throw std::invalid_argument(message);
}

double parse_double(std::string_view key, std::string_view text) {
  double value = 0;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || result.ec != std::errc() || result.ptr != text.data() + text.size() ||
      !std::isfinite(value)) {
    fail("bad value '" + std::string(text) + "' for " + std::string(key) + ": not a number");
  }
  return value;
}

std::uint64_t parse_uint(std::string_view key, std::string_view text) {
  std::uint64_t value = 0;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || result.ec != std::errc() || result.ptr != text.data() + text.size()) {
    fail("bad value '" + std::string(text) + "' for " + std::string(key) +
         ": not a non-negative integer");
  }
  return value;
}

double parse_probability(std::string_view key, std::string_view text) {
  const double p = parse_double(key, text);
  if (p < 0 || p > 1) {
    fail("bad value '" + std::string(text) + "' for " + std::string(key) +
         ": a probability must be in [0, 1]");
  }
  return p;
}

// Calls `each(key, value)` for every "key=value" of a comma-separated list.
template <typename Each>
void for_each_pair(std::string_view spec, const char* what, Each each) {
  while (!spec.empty()) {
    const std::size_t comma = spec.find(',');
    const std::string_view item = spec.substr(0, comma);
    spec = comma == std::string_view::npos ? std::string_view() : spec.substr(comma + 1);
    if (item.empty()) continue;
    const std::size_t eq = item.find('=');
    if (eq == std::string_view::npos || eq == 0) {
      fail(std::string(what) + ": expected key=value, got '" + std::string(item) + "'");
    }
    each(item.substr(0, eq), item.substr(eq + 1));
  }
}

bool set_fault(Faults& faults, std::string_view key, std::string_view value) {
  if (key == "corrupt") {
    faults.corrupt = parse_probability(key, value);
  } else if (key == "garbage") {
    faults.garbage = parse_probability(key, value);
  } else if (key == "drop") {
    faults.drop = parse_probability(key, value);
  } else if (key == "overflow") {
    faults.overflow = parse_probability(key, value);
  } else {
    return false;
  }
  return true;
}

bool all_finite(const Truth& truth) {
  if (!std::isfinite(truth.field_ut)) return false;
  for (const auto& row : truth.soft_iron) {
    for (double v : row) {
      if (!std::isfinite(v)) return false;
    }
  }
  for (double v : truth.hard_iron_ut) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

double determinant(const double k[3][3]) {
  return k[0][0] * (k[1][1] * k[2][2] - k[1][2] * k[2][1]) -
         k[0][1] * (k[1][0] * k[2][2] - k[1][2] * k[2][0]) +
         k[0][2] * (k[1][0] * k[2][1] - k[1][1] * k[2][0]);
}

}  // namespace

Faults parse_faults(const std::string& spec) {
  Faults faults;
  for_each_pair(spec, "faults", [&](std::string_view key, std::string_view value) {
    if (!set_fault(faults, key, value)) {
      fail("faults: unknown fault '" + std::string(key) +
           "' (known: corrupt, garbage, drop, overflow)");
    }
  });
  return faults;
}

namespace {

// The checks a truth from a file or from the code both pass (validate and parse_truth_json).
void check_truth(const Truth& truth) {
  if (!all_finite(truth)) fail("truth: field_ut, soft_iron and hard_iron_ut must be finite");
  if (truth.field_ut <= 0) fail("truth: field_ut must be > 0 uT");
  if (std::abs(determinant(truth.soft_iron)) < 1e-12) fail("truth: soft_iron is singular");
}

}  // namespace

Truth parse_truth_json(const std::string& json_text) {
  const auto json = nlohmann::json::parse(json_text, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded() || !json.is_object()) fail("truth: not a JSON object");
  Truth truth;
  for (const auto& [key, value] : json.items()) {
    if (key == "field_ut") {
      if (!value.is_number()) fail("truth: \"field_ut\" must be a number (uT)");
      truth.field_ut = value.get<double>();
    } else if (key == "soft_iron") {
      if (!value.is_array() || value.size() != 3) fail("truth: \"soft_iron\" must be a 3x3 array");
      for (std::size_t r = 0; r < 3; ++r) {
        const auto& row = value[r];
        if (!row.is_array() || row.size() != 3) fail("truth: \"soft_iron\" must be a 3x3 array");
        for (std::size_t c = 0; c < 3; ++c) {
          if (!row[c].is_number()) fail("truth: \"soft_iron\" entries must be numbers");
          truth.soft_iron[r][c] = row[c].get<double>();
        }
      }
    } else if (key == "hard_iron_ut") {
      if (!value.is_array() || value.size() != 3) fail("truth: \"hard_iron_ut\" must be 3 numbers");
      for (std::size_t i = 0; i < 3; ++i) {
        if (!value[i].is_number()) fail("truth: \"hard_iron_ut\" must be 3 numbers");
        truth.hard_iron_ut[i] = value[i].get<double>();
      }
    } else {
      // The old {"K", "b"} in counts meant a different field on every chip and gain.
      fail("truth: unknown key \"" + key + "\" (known: field_ut, soft_iron, hard_iron_ut)");
    }
  }
  check_truth(truth);
  return truth;
}

Truth load_truth_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) fail("truth: cannot read '" + path + "'");
  std::ostringstream text;
  text << in.rdbuf();
  try {
    return parse_truth_json(text.str());
  } catch (const std::invalid_argument& e) {
    fail(std::string(e.what()) + " (in '" + path + "')");
  }
}

void validate(const SimOptions& o) {
  if (o.format == protocol::Format::automatic) {
    fail("format: the simulator needs a concrete format (binary, ascii or motioncal)");
  }
  if (!std::isfinite(o.rate_hz) || o.rate_hz < 0) fail("rate: must be a number >= 0 Hz");
  if (!std::isfinite(o.noise_counts) || o.noise_counts < 0) fail("noise: must be >= 0 counts");
  if (!std::isfinite(o.cap_deg) || o.cap_deg <= 0 || o.cap_deg > 180) {
    fail("cap: half-angle must be in (0, 180] degrees");
  }
  const double axis_norm2 =
      o.cap_axis[0] * o.cap_axis[0] + o.cap_axis[1] * o.cap_axis[1] + o.cap_axis[2] * o.cap_axis[2];
  if (!std::isfinite(axis_norm2) || axis_norm2 < 1e-24) fail("cap-axis: must be a non-zero vector");
  for (double p : {o.faults.corrupt, o.faults.garbage, o.faults.drop, o.faults.overflow}) {
    if (!(p >= 0 && p <= 1)) fail("faults: probabilities must be in [0, 1]");
  }
  check_truth(o.truth);
  if (!protocol::lsb_per_gauss(o.chip, o.gain_code)) {
    fail(std::string("gain: code ") + std::to_string(o.gain_code) +
         " is not a gain setting of the " + protocol::to_string(o.chip) +
         " (hmc5883l: 0..7, qmc5883l: 0..1)");
  }
  if (o.stuck_axis < -1 || o.stuck_axis > 2) fail("stuck: axis must be x, y or z");
  if (!std::isfinite(o.turn_deg_per_frame) || o.turn_deg_per_frame <= 0 ||
      o.turn_deg_per_frame > 90) {
    fail("turn: must be in (0, 90] degrees per frame");
  }
}

SimOptions parse_sim_spec(const std::string& spec_text) {
  std::string_view spec = spec_text;
  if (spec == "sim") spec = {};
  if (spec.substr(0, 4) == "sim:") spec.remove_prefix(4);
  SimOptions o;
  const char* what = "sim spec";
  bool field_set = false;
  for_each_pair(spec, what, [&](std::string_view key, std::string_view value) {
    try {
      if (key == "rate") {
        o.rate_hz = parse_double(key, value);
      } else if (key == "count") {
        o.count = parse_uint(key, value);
      } else if (key == "seed") {
        o.seed = parse_uint(key, value);
      } else if (key == "noise") {
        o.noise_counts = parse_double(key, value);
      } else if (key == "format") {
        const auto format = protocol::parse_format(std::string(value));
        if (!format || *format == protocol::Format::automatic) {
          fail("bad value '" + std::string(value) + "' for format (binary, ascii or motioncal)");
        }
        o.format = *format;
      } else if (key == "chip") {
        const auto chip = protocol::parse_chip(std::string(value));
        if (!chip) fail("bad value '" + std::string(value) + "' for chip (hmc5883l or qmc5883l)");
        o.chip = *chip;
      } else if (key == "cap") {
        o.cap_deg = parse_double(key, value);
      } else if (key == "cap-axis" || key == "cap_axis") {
        // X:Y:Z, since ',' separates the spec's keys.
        std::string_view rest = value;
        for (int k = 0; k < 3; ++k) {
          const std::size_t colon = rest.find(':');
          if ((k < 2) != (colon != std::string_view::npos)) {
            fail("bad value '" + std::string(value) + "' for cap-axis (X:Y:Z)");
          }
          o.cap_axis[k] = parse_double(key, rest.substr(0, colon));
          rest = colon == std::string_view::npos ? std::string_view() : rest.substr(colon + 1);
        }
      } else if (key == "gain") {
        const std::uint64_t code = parse_uint(key, value);
        if (code > 255) fail("bad value '" + std::string(value) + "' for gain");
        o.gain_code = static_cast<std::uint8_t>(code);
      } else if (key == "turn") {
        o.turn_deg_per_frame = parse_double(key, value);
      } else if (key == "stuck") {
        if (value != "x" && value != "y" && value != "z")
          fail("bad value '" + std::string(value) + "' for stuck (x, y or z)");
        o.stuck_axis = value[0] - 'x';
      } else if (key == "truth") {
        const double field_ut = o.truth.field_ut;
        const bool field_given = field_set;
        o.truth = load_truth_file(std::string(value));
        if (field_given) o.truth.field_ut = field_ut;  // field= wins whatever the order
      } else if (key == "field") {
        o.truth.field_ut = parse_double(key, value);
        field_set = true;
      } else if (!set_fault(o.faults, key, value)) {
        fail("unknown key '" + std::string(key) +
             "' (known: rate, count, seed, noise, format, chip, gain, cap, cap-axis, turn, "
             "stuck, corrupt, garbage, drop, overflow, truth, field)");
      }
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string(what) + ": " + e.what());
    }
  });
  try {
    validate(o);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(what) + ": " + e.what());
  }
  return o;
}

}  // namespace magcal::sim
