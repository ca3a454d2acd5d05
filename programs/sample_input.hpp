// The file of samples of `magcal fit` and `magcal verify`, read and told of by one function: the
// reader's errors, its warnings and "no samples" on stderr, the --chip and --units that stand
// for the file's own lines, the overflow markers left out, and the counts of what was left out
// for the JSON's "samples". One place, so the two commands cannot tell different things of one
// file.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "magcal/input/sample_file.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/report.hpp"

namespace magcal::programs {

class FileSamples;

// The command reading the file, as its messages name it.
struct SampleCommand {
  std::string_view program;  // "magcal fit": the prefix of its messages
  // The command line reading decoded samples from stdin, which a binary capture's hint names
  // after "magcal decode FILE | ": "magcal fit -".
  std::string_view from_stdin;
};

struct SampleInputOptions {
  std::string input;  // path (gzip or not, told by its first bytes), or "-" for stdin
  input::SampleFileOptions file;
  std::optional<protocol::Chip> chip;            // --chip
  report::Units units = report::Units::unknown;  // --units
};

struct SampleInput {
  std::string name;        // the input in messages: its path, or "stdin"
  input::SampleFile file;  // the samples without the overflow markers (none with `passes`)
  report::Units units = report::Units::unknown;  // --units, or the unit the file fixes
  report::InputCounts counts;                    // lines skipped, overflow samples left out
};

// Reads the samples and says on stderr what the reader warns of and what was left out. Throws
// InputError "NAME: ..." for the reader's errors (a binary capture's completed with the pipe
// into `command`) and for a file without samples (the message counts the lines read past), and
// cli::UsageError for a --units the file contradicts. With `passes` (--low-memory) the file is
// read into a FileSamples emplaced there instead, its passes leaving out the overflow markers.
SampleInput read_sample_input(const SampleCommand& command, const SampleInputOptions& options,
                              std::optional<FileSamples>* passes = nullptr);

// Brings the samples, in `from`, to the unit `to` of the calibration they are put under (verify's
// --calibration, fit's --prior: `side` names it, "the prior (R.json)") when both are known:
// converted between uT, gauss and mG. Throws InputError "NAME: ..." when one of the two is
// counts (no gain to convert by) or a sample would become infinite. Returns whether it
// converted.
bool to_side_file_units(std::vector<Eigen::Vector3d>& samples, report::Units from, report::Units to,
                        const std::string& name, const std::string& side);

}  // namespace magcal::programs
