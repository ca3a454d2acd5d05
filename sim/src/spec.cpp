// The simulator's option table and what reads through it: the daemon's `--device sim:...`
// spec, magcal-sim's --faults, the --truth JSON file; and the options' validation.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <deque>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "magcal/sim/option_table.hpp"

namespace magcal::sim {
namespace {

[[noreturn]] void fail(const std::string& message) {
  throw std::invalid_argument(message);
}

// The setters' parsers. Each throws std::invalid_argument with a phrase that completes
// "<option> '<value>' ..." (cli::Option's convention).
double number(std::string_view text) {
  double value = 0;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || result.ec != std::errc() || result.ptr != text.data() + text.size() ||
      !std::isfinite(value)) {
    fail("is not a number");
  }
  return value;
}

std::uint64_t whole_number(std::string_view text) {
  std::uint64_t value = 0;
  const auto result = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || result.ec != std::errc() || result.ptr != text.data() + text.size()) {
    fail("is not a non-negative integer");
  }
  return value;
}

double probability(std::string_view text) {
  const double p = number(text);
  if (p < 0 || p > 1) fail("is not a probability in [0, 1]");
  return p;
}

// X:Y:Z, since ',' separates a spec's keys; X,Y,Z too, which a command line allows.
void set_axis(double axis[3], std::string_view text) {
  const char separator = text.find(':') != std::string_view::npos ? ':' : ',';
  std::string_view rest = text;
  for (int k = 0; k < 3; ++k) {
    const std::size_t cut = rest.find(separator);
    if ((k < 2) != (cut != std::string_view::npos)) fail("is not X:Y:Z");
    axis[k] = number(rest.substr(0, cut));
    rest = cut == std::string_view::npos ? std::string_view() : rest.substr(cut + 1);
  }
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
    fail("format: the simulator needs a concrete format (" +
         protocol::format_names({protocol::Format::automatic}) + ")");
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

const ChipDefaults& chip_defaults(protocol::Chip chip) {
  for (const ChipDefaults& row : kChipDefaults)
    if (row.chip == chip) return row;
  return kChipDefaults[0];
}

// "the chip's: hmc5883l 75, qmc5883l 50": a per-chip default as --help shows it, from
// kChipDefaults (static: the option table keeps a view of it).
static std::string_view chip_defaults_text(double (*field)(const ChipDefaults&)) {
  static std::deque<std::string> texts;  // push_back keeps the earlier ones where they are
  std::string text = "the chip's:";
  for (const ChipDefaults& row : kChipDefaults) {
    char value[32];
    std::snprintf(value, sizeof value, "%g", field(row));
    text +=
        std::string(text.back() == ':' ? " " : ", ") + protocol::to_string(row.chip) + " " + value;
  }
  texts.push_back(std::move(text));
  return texts.back();
}

const std::vector<cli::Option<SimSettings>>& sim_option_table() {
  using S = SimSettings;
  using V = const std::string&;
  static const std::vector<cli::Option<S>> table = {
      {{"format", "F", "binary",
        cli::lasting_text("what the bridge sends: one of " +
                          protocol::format_names({protocol::Format::automatic}))},
       [](S& s, V v) {
         const auto format = protocol::parse_format(v);
         if (!format || *format == protocol::Format::automatic)
           fail("is not one of " + protocol::format_names({protocol::Format::automatic}));
         s.options.format = *format;
       }},
      {{"chip", "C", "hmc5883l",
        cli::lasting_text("the magnetometer: one of " + protocol::chip_names())},
       [](S& s, V v) {
         const auto chip = protocol::parse_chip(v);
         if (!chip) fail("is not one of " + protocol::chip_names());
         s.options.chip = *chip;
         s.chip_named = true;
       }},
      {{"gain", "CODE",
        chip_defaults_text([](const ChipDefaults& d) { return double(d.gain_code); }),
        cli::lasting_text("the chip's gain code, sent in binary frames (hmc5883l: CRB GN " +
                          protocol::supported_gain_codes_text(protocol::Chip::hmc5883l) +
                          "; qmc5883l: RNG " +
                          protocol::supported_gain_codes_text(protocol::Chip::qmc5883l) + ")")},
       [](S& s, V v) {
         const std::uint64_t code = whole_number(v);
         if (code > 255) fail("is not a gain code 0..255");
         s.gain_code = static_cast<std::uint8_t>(code);
       }},
      {{"rate", "HZ", chip_defaults_text([](const ChipDefaults& d) { return d.rate_hz; }),
        "frames per second, 0 = as fast as possible (a rate the chip lacks only paces a test; "
        "magcald's /device flags it as simulated_rate)"},
       [](S& s, V v) { s.rate_hz = number(v); }},
      {{"count", "N", "until interrupted", "frames to emit"},
       [](S& s, V v) { s.options.count = whole_number(v); }},
      {{"seed", "N", "1", "random seed"}, [](S& s, V v) { s.options.seed = whole_number(v); }},
      {{"noise", "SIGMA", "3.6", "Gaussian sensor noise, counts"},
       [](S& s, V v) { s.options.noise_counts = number(v); }},
      {{"truth", "FILE.json", "the thesis's shape",
        "{\"field_ut\": F, \"soft_iron\": [[..],[..],[..]], \"hard_iron_ut\": [..]}: the "
        "field and the distortion the sensor sees"},
       [](S& s, V v) {
         if (v.empty()) fail("is not a file name");
         s.truth_path = v;
       }},
      {{"field", "UT", "48, mid-latitude", "the field's strength, uT (over the truth file's)"},
       [](S& s, V v) { s.field_ut = number(v); }},
      {{"cap", "DEG", "180 = all", "directions within DEG of the cap's axis"},
       [](S& s, V v) { s.options.cap_deg = number(v); }},
      {{"cap-axis", "X:Y:Z", "0:0:1", "axis of the cap"},
       [](S& s, V v) { set_axis(s.options.cap_axis, v); }},
      {{"turn", "DEG", "3", "RMS turning speed, degrees per frame"},
       [](S& s, V v) { s.options.turn_deg_per_frame = number(v); }},
      {{"stuck", "x|y|z", "", "a failing sensor: that axis reads 17 counts"},
       [](S& s, V v) {
         if (v != "x" && v != "y" && v != "z") fail("is not x, y or z");
         s.options.stuck_axis = v[0] - 'x';
       }},
      // The faults: the rows whose value is a probability P (parse_faults reads only these).
      {{"corrupt", "P", "0", "probability a frame has a corrupted byte"},
       [](S& s, V v) { s.options.faults.corrupt = probability(v); }},
      {{"garbage", "P", "0", "probability of a burst of random bytes before a frame"},
       [](S& s, V v) { s.options.faults.garbage = probability(v); }},
      {{"drop", "P", "0", "probability a frame is cut short"},
       [](S& s, V v) { s.options.faults.drop = probability(v); }},
      {{"overflow", "P", "0", "probability a reading has an axis in overflow"},
       [](S& s, V v) { s.options.faults.overflow = probability(v); }},
  };
  return table;
}

SimOptions finish(const SimSettings& settings) {
  SimOptions o = settings.options;
  const ChipDefaults& defaults = chip_defaults(o.chip);
  o.rate_hz = settings.rate_hz.value_or(defaults.rate_hz);
  o.gain_code = settings.gain_code.value_or(defaults.gain_code);
  if (!settings.truth_path.empty()) o.truth = load_truth_file(settings.truth_path);
  if (settings.field_ut) o.truth.field_ut = *settings.field_ut;
  validate(o);
  return o;
}

namespace {

bool is_fault_row(const cli::OptionText& row) {
  return row.value_name == "P";
}

std::string key_names(bool faults_only) {
  std::string names;
  for (const auto& row : sim_option_table()) {
    if (faults_only && !is_fault_row(row)) continue;
    names += (names.empty() ? "" : ", ") + std::string(row.name);
  }
  return names;
}

// Applies every key=value of `spec` through the table's rows. `what` opens each message.
// A key given twice is refused, as in magcald's config file: the last silently winning would
// hide which of the two the operator meant.
void apply_pairs(std::string_view spec, const char* what, bool faults_only, SimSettings& settings) {
  std::set<std::string> seen;
  for_each_pair(spec, what, [&](std::string_view given_key, std::string_view value) {
    std::string key(given_key);
    std::replace(key.begin(), key.end(), '_', '-');  // cap_axis as cap-axis
    const auto& table = sim_option_table();
    const auto row = std::find_if(table.begin(), table.end(), [&](const auto& r) {
      return r.name == key && (!faults_only || is_fault_row(r));
    });
    if (row == table.end()) {
      fail(std::string(what) + ": unknown " + (faults_only ? "fault" : "key") + " '" +
           std::string(given_key) + "' (known: " + key_names(faults_only) + ")");
    }
    if (!seen.insert(key).second) fail(std::string(what) + ": key '" + key + "' is given twice");
    try {
      row->set(settings, std::string(value));
    } catch (const std::invalid_argument& e) {
      fail(std::string(what) + ": " + key + " '" + std::string(value) + "' " + e.what());
    }
  });
}

}  // namespace

Faults parse_faults(const std::string& spec) {
  SimSettings settings;
  apply_pairs(spec, "faults", /*faults_only=*/true, settings);
  return settings.options.faults;
}

SimSpec parse_sim_spec(const std::string& spec_text, protocol::Chip default_chip) {
  std::string_view spec = spec_text;
  if (spec == "sim") spec = {};
  if (spec.substr(0, 4) == "sim:") spec.remove_prefix(4);
  const char* what = "sim spec";
  SimSettings settings;
  settings.options.chip = default_chip;  // before the keys, so the chip's defaults follow a key
  apply_pairs(spec, what, /*faults_only=*/false, settings);
  try {
    return {finish(settings), settings.chip_named};
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(what) + ": " + e.what());
  }
}

SimOptions parse_sim_spec(const std::string& spec) {
  return parse_sim_spec(spec, SimOptions{}.chip).options;
}
}  // namespace magcal::sim
