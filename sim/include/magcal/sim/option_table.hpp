// The simulator's options, one row each (name, value, default, help, setter). magcal-sim's
// `--key value` and the daemon's `--device sim:key=value,...` both read them through this
// table, so the two name, parse and check every option alike.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "magcal/cli/option_table.hpp"
#include "magcal/sim/simulator.hpp"

namespace magcal::sim {

// What the rows set. The truth file is read by finish(), after every row, so `field` wins over
// the file's field whatever their order; so are the chip's default rate and gain
// (kChipDefaults), so `chip=qmc5883l` alone starts at the QMC5883L's rate and range.
struct SimSettings {
  SimOptions options;
  std::string truth_path;
  std::optional<double> field_ut;
  std::optional<double> rate_hz;
  std::optional<std::uint8_t> gain_code;
  bool chip_named = false;  // a `chip` key was given (the daemon's --chip yields to it)
};

const std::vector<cli::Option<SimSettings>>& sim_option_table();

// The options the settings describe: the truth file read, the field applied, all validated.
// Throws std::invalid_argument naming the option at fault.
SimOptions finish(const SimSettings& settings);

}  // namespace magcal::sim
