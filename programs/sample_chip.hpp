// The chip the samples of a file came from, as `magcal fit` and `magcal verify` take it: their
// --chip row, the file's "# chip:" line that --chip stands for, and the overflow markers of that
// chip left out of the samples. One place, so the two commands cannot judge a file differently.
#pragma once

#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/report.hpp"

namespace magcal::programs {

class FileSamples;  // file_samples.hpp: magcal-client, which takes the row only, lacks it

// The --chip row's help for a command that takes the chip for `uses`.
inline std::string_view chip_option_help(std::string_view uses) {
  return cli::lasting_text("the chip the samples came from (one of " + protocol::chip_names() +
                           ") as a \"# chip: C\" line names it (" + std::string(uses) +
                           "): for samples piped from magcal decode --chip C");
}

// The --chip row for a command whose options keep the chip where `chip_of` finds it.
template <class Target, std::optional<protocol::Chip>& (*chip_of)(Target&)>
cli::Option<Target> chip_option_row(std::string_view uses) {
  return {{"chip", "C", "the file's \"# chip:\" line, else hmc5883l", chip_option_help(uses)},
          [](Target& o, const std::string& v) {
            chip_of(o) = protocol::parse_chip(v);
            if (!chip_of(o)) throw std::invalid_argument("is not one of " + protocol::chip_names());
          }};
}

// --chip as a "# chip: C (configured)" line would set it: the operator's word, checked against
// the file's own line (an InputError naming both when they differ). Nothing without --chip.
void apply_chip_option(input::SampleFile& file, std::optional<protocol::Chip> chip,
                       const std::string& name);

// Leaves out the samples with an axis at the overflow marker of the samples' chip
// (protocol::is_overflow_count, as the decoders drop them): of `file`, or of the passes of
// `low_memory` when given. Only in counts or an unknown unit (a marker is a count); the chip is
// the file's (its "# chip:" line, or --chip), else the HMC5883L, as magcal decode takes a text
// line's. Warns "PROGRAM: NAME: warning: N samples ..." on stderr when it leaves any out, and
// returns how many, for the JSON's samples.overflow.
std::size_t drop_overflow_samples(std::string_view program, const std::string& name,
                                  input::SampleFile& file, report::Units units,
                                  FileSamples* low_memory = nullptr);

}  // namespace magcal::programs
