#include "verify_options.hpp"

#include <algorithm>
#include <stdexcept>

#include "accept_option.hpp"
#include "sample_chip.hpp"
#include "units_option.hpp"

namespace magcal::programs {
namespace {

// A row of the FILE table naming an option of --daemon: magcal hands a command line with
// --daemon over to magcal-client (magcal_main.cpp), so here it lacks that.
[[noreturn]] void needs_daemon(const char* option) {
  throw cli::UsageError(std::string("--") + option + " needs --daemon");
}

report::Units& units_of(VerifyOptions& options) {
  return options.units;
}

std::optional<protocol::Chip>& chip_of(VerifyOptions& options) {
  return options.chip;
}

}  // namespace

const std::vector<VerifyOption>& verify_options() {
  using O = VerifyOptions;
  using V = const std::string&;
  constexpr bool reads_file = true;
  // The rows up to --chip, the --units pair shared with `magcal fit`, then the rest.
  static const std::vector<VerifyOption> table = [] {
    std::vector<VerifyOption> rows = {
        {{{"calibration", "F", "", "the result JSON holding the calibration (required)"},
          [](O& o, V v) {
            if (v.empty()) throw std::invalid_argument("is not a file name");
            o.calibration = v;
          }}},
        {{{"accept", "FILE|k=v,...", "",
           "acceptance limits, as `magcal fit --accept`, over the default limits (each one given "
           "overrides its default); verdicts is for fits only (an error in a list, left out of a "
           "file)"},
          [](O& o, V v) { o.accept = verification_accept_argument(v); }}},
        {{{"columns", "a,b,c", "", "the three columns holding x,y,z (as `magcal fit`)"},
          [](O& o, V v) {
            try {
              o.file.columns = input::parse_column_list(v);
            } catch (const std::invalid_argument& error) {
              throw cli::UsageError(error.what());
            }
          }},
         reads_file},
        {{{"skip-bad", "", "",
           "skip malformed lines (counted in samples.skipped_lines, as a torn last line is) "
           "instead of failing"},
          [](O& o, V) { o.file.skip_bad = true; }},
         reads_file},
        {chip_option_row<O, chip_of>("its overflow markers, left out as by `magcal fit`"),
         reads_file},
        {{{"daemon", "URL", "",
           "ask magcald (e.g. http://127.0.0.1:8750) instead of reading a FILE"},
          [](O&, V) { throw cli::UsageError("--daemon is served by magcal-client"); }}},
        {{{"session", "ID", "", "with --daemon: the session whose samples are verified"},
          [](O&, V) { needs_daemon("session"); }}},
        {{{"token-file", "F", "", "with --daemon: bearer token, first line of F"},
          [](O&, V) { needs_daemon("token-file"); }}},
        {{{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }}},
    };
    auto at = std::find_if(rows.begin(), rows.end(),
                           [](const VerifyOption& row) { return row.name == "daemon"; });
    for (const cli::Option<O>& units : units_option_rows<O, units_of>(
             cli::lasting_text("unit of the samples in FILE: one of " + unit_names() +
                               ". uT, gauss and mG are converted to the calibration's unit; a "
                               "unit that cannot be is an error")))
      at = rows.insert(at, VerifyOption{units, reads_file}) + 1;
    return rows;
  }();
  return table;
}

std::vector<const cli::OptionText*> verify_option_rows() {
  std::vector<const cli::OptionText*> rows;
  for (const VerifyOption& row : verify_options()) rows.push_back(&row);
  return rows;
}

}  // namespace magcal::programs
