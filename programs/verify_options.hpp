// The options of `magcal verify`, one table for both programs that serve it: magcal reads them
// for a FILE, magcal-client (--daemon) derives from the rows that say how to read FILE the names
// it refuses as misplaced, so the two cannot list different ones.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/acceptance.hpp"
#include "magcal/report/report.hpp"

namespace magcal::programs {

struct VerifyOptions {
  std::string calibration;
  std::optional<report::AcceptanceLimits> accept;
  input::SampleFileOptions file;
  report::Units units = report::Units::unknown;  // of the samples in FILE, as given
  std::optional<protocol::Chip> chip;  // --chip: as the file's "# chip: C (configured)" line
  std::string input;
  bool help = false;
};

// A row of the table. `reads_file`: the option says how to read FILE, which --daemon does not
// take (magcald reads its own samples).
struct VerifyOption : cli::Option<VerifyOptions> {
  bool reads_file = false;
};

// Every option of `magcal verify` FILE, in --help's order; the parser and --help both come from
// it. --daemon and what goes with it are rows too, so that one --help names them all.
const std::vector<VerifyOption>& verify_options();

// The table's rows as the parser and --help take them.
std::vector<const cli::OptionText*> verify_option_rows();

}  // namespace magcal::programs
