// `magcal fit [options] FILE|-`: fit a calibration to a file of samples, print the result JSON
// (the same JSON as the daemon's /result) or an export of it on stdout.
// Exit status: 0 a result (any verdict; with --accept: passed), 1 a refusal (of the fit or of
// the export), 2 a usage or input error, 3 a result that fails --accept.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include "accept_option.hpp"
#include "commands.hpp"
#include "export_option_rows.hpp"
#include "file_samples.hpp"
#include "input_error.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/fit_request.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"
#include "sample_chip.hpp"
#include "sample_input.hpp"
#include "units_option.hpp"

namespace magcal::programs {
namespace {

constexpr const char* kFitUsageLine = "usage: magcal fit [options] FILE|-";

constexpr const char* kFitAbout =
    "Fits a magnetometer calibration C = K (m - b) to the samples in FILE (or stdin with '-')\n"
    "and prints the result JSON on stdout. Exit status: 0 a result (read quality.verdict:\n"
    "good, marginal or poor), 1 a refusal: the data cannot determine a calibration (named on\n"
    "stderr; with --format json, the default, the refusal JSON is printed on stdout, with\n"
    "another format nothing is) or the --format target refuses it (an export refusal: named\n"
    "on stderr, nothing on stdout), 2 a usage or input error (named on stderr), 3 the result\n"
    "fails --accept (the failing checks are named on stderr).\n"
    "\n"
    "Input: one sample per line, numbers separated by commas and/or whitespace, or by ';' (then\n"
    "commas are decimal commas: \"1,5;2,5;3,5\"); every data line has as many fields as the\n"
    "first, and decimal commas between blanks (\"1,5 2,5 3,5\") are an error. Lines starting\n"
    "with '#', blank lines, metadata lines before the data (more words than numbers,\n"
    "'Calibration run 7', 'Log, 100 Hz, 3 axes'; a 'key,value' pair, 'Fs,50.00'; a sketch's\n"
    "banner, 'Max Value: 800.00 uT', '-----') and the header (the line of names the data\n"
    "follows; one before it is a title) are skipped; a header naming magnetometer columns (mx,\n"
    "mag_x, magX, ...) selects them, else x, y, z, else the first three numbers past a time\n"
    "column; without a header or --columns a line holds three numbers (as magcal decode reads\n"
    "it): more are an error naming them, as they may be a time or an accelerometer;\n"
    "magcald's x_uT,y_uT,z_uT (or _gauss, _mG, _counts, from GET /samples) also sets the\n"
    "unit, as MotionCal 'Raw:' lines set uT: a --units that contradicts it is an error; its\n"
    "\"# chip: NAME\" line before the header is the exports' driver (without one, or with\n"
    "\"# chip: NAME (default)\", magcald's default chip for a device that does\n"
    "not identify it and no --chip, or \"(unrecorded)\", a session saved\n"
    "before magcald told configured from default, a px4 export's frame is a guess, warned on\n"
    "stderr unless --driver is given; \"(configured)\" is magcald's --chip, the operator's\n"
    "word); lines naming two chips are an error.\n"
    "Also read: Arduino serial-monitor timestamps\n"
    "('12:01:02.345 -> '), MotionCal 'Raw:' lines, JSON lines ({\"mx\": ..} or {\"mag\": [..]}),\n"
    "lines with axis labels as magcal decode reads them ('X: 12  Y: -5  Z: 300', 'x=12 y=-5\n"
    "z=300', 'Mag: 12, -5, 300'; values as written, in --units; not mixed with other data\n"
    "lines; a line of another tag, 'Acc: ..' among 'Mag: ..', is a bad line when on at most 1\n"
    "line in 100 (a serial glitch: --skip-bad skips it), else two sensors, an error), and gzip\n"
    "(told by its first bytes, in a file of any name or on stdin). Lines end in LF, CRLF or a\n"
    "bare CR. A last line without a line end that is cut short (a capture stopped mid-line) is\n"
    "left out, warned of and counted in samples.skipped_lines; any other bad line is an error\n"
    "unless --skip-bad.\n"
    "Samples in counts (or with no --units) with an axis at the chip's overflow marker (HMC5883L\n"
    "-4096, QMC5883L -32768 or 32767; the chip of --chip or the \"# chip:\" line, else the\n"
    "HMC5883L, as magcal decode's --chip) are left out, counted in samples.overflow, as by\n"
    "magcal verify.\n";

struct FitCommandOptions {
  fit::FitOptions fit;
  input::SampleFileOptions file;
  report::ExportFormat format = report::ExportFormat::json;
  report::ExportOptions export_options;
  std::optional<report::AcceptanceLimits> accept;
  std::string input;                   // path, or "-" for stdin
  std::string prior;                   // path of an earlier result JSON, empty for none
  std::optional<protocol::Chip> chip;  // --chip: as the file's "# chip: C (configured)" line
  bool low_memory = false;  // read the file again for each pass of the fit instead of holding it
  // --model (other than auto) and --form as given: a prior decides both
  std::vector<std::string> shape_options;
  bool help = false;
};

double parse_positive_number(const std::string& text) {
  double value = 0;
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), last, value);
  if (text.empty() || ec != std::errc() || ptr != last || !std::isfinite(value) || value <= 0)
    throw std::invalid_argument("is not a positive number");
  return value;
}

report::Units& units_of(FitCommandOptions& options) {
  return options.fit.units;
}

report::ExportOptions& export_of(FitCommandOptions& options) {
  return options.export_options;
}

std::optional<protocol::Chip>& chip_of(FitCommandOptions& options) {
  return options.chip;
}

// Every option of `magcal fit`: the parser and --help both come from this table.
const std::vector<cli::Option<FitCommandOptions>>& fit_options() {
  using O = FitCommandOptions;
  using V = const std::string&;
  // The rows up to --format, the shared --units pair and export rows, then the rest.
  static const std::vector<cli::Option<O>> table = [] {
    std::vector<cli::Option<O>> rows = {
        {{"model", "M", "auto: the richest model the data supports",
          "auto, offset (hard iron only), diagonal (axis-aligned ellipsoid) or full (general "
          "ellipsoid)"},
         [](O& o, V v) {
           const auto model = fit::parse_model(v);
           if (!model) throw std::invalid_argument("is not one of " + fit::model_names());
           o.fit.model = *model;
           // The last --model counts; auto is what a prior does anyway (the model chosen).
           std::erase(o.shape_options, "--model");
           if (*model != fit::Model::automatic) o.shape_options.push_back("--model");
         }},
        {{"form", "F", "symmetric: K adds no rotation", "symmetric or upper (upper-triangular K)"},
         [](O& o, V v) {
           const auto form = fit::parse_form(v);
           if (!form) throw std::invalid_argument("is not one of " + fit::form_names());
           o.fit.form = *form;
           o.shape_options.push_back("--form");
         }},
        {{"field", "F", "1", "scale K so the calibrated field has magnitude F (0.001 to 1000000)"},
         [](O& o, V v) {
           o.fit.field = parse_positive_number(v);
           // As magcald's /fit: K scales with 1/field, and outside this a C float cannot hold it.
           if (!report::valid_target_field(*o.fit.field))
             throw std::invalid_argument("is not " + report::target_field_rule());
         }},
        {{"columns", "a,b,c", "the header's magnetometer columns, else the line's three numbers",
          "the three columns holding x,y,z: 1-based indices or header names (matched as the "
          "header's own: without case and '_', '.', '-', ' '), three different ones, e.g. "
          "4,5,6 or mx,my,mz"},
         [](O& o, V v) {
           try {
             o.file.columns = input::parse_column_list(v);
           } catch (const std::invalid_argument& error) {
             throw cli::UsageError(error.what());
           }
         }},
        chip_option_row<O, chip_of>("its overflow markers; the exports' driver"),
        {{"skip-bad", "", "",
          "skip malformed lines (counted in samples.skipped_lines, as a torn last line is) "
          "instead of failing"},
         [](O& o, V) { o.file.skip_bad = true; }},
        {{"format", "X", "json",
          "json, c (C initialisers), ardupilot (COMPASS_* .param file) or px4 (param set "
          "CAL_MAG0_* lines)"},
         [](O& o, V v) {
           const auto format = report::parse_export_format(v);
           if (!format)
             throw std::invalid_argument("is not one of " + report::export_format_names());
           o.format = *format;
         }},
        {{"prior", "R.json", "",
          "keep K from an earlier full or diagonal calibration (its result JSON) and fit only b "
          "and the field scale: a quick re-check from a small rotation; the result has the "
          "prior's model and form (not with --form, nor with a --model but auto); samples in "
          "another field unit (--units) are converted to the prior's, the result's unit; a prior "
          "the samples no longer fit is reported (PRIOR_MISMATCH, poor; its message and "
          "quality.prior_remedy say whether to fit these samples again without --prior or to "
          "calibrate again from a full rotation), and so is a field more than 2 times the "
          "prior's (samples in another unit: give --units)"},
         [](O& o, V v) {
           if (v.empty()) throw std::invalid_argument("is not a file name");
           o.prior = v;
         }},
        {{"no-outlier-rejection", "", "",
          "use every sample (default: samples far off the ellipsoid are excluded and counted in "
          "samples.outliers)"},
         [](O& o, V) { o.fit.reject_outliers = false; }},
        {{"low-memory", "", "",
          "memory stays flat however long FILE is: the file is read again for each of the fit's "
          "passes instead of held (how many times, measured: fit/README.md, \"Memory\"; 1e6 "
          "lines take ~1 s, not 0.2 s); the result is the same. Not with - or --prior"},
         [](O& o, V) { o.low_memory = true; }},
        {{"accept", "FILE|k=v,...", "",
          "acceptance limits (a file of key = value lines, or e.g. "
          "coverage_min=0.9,radius_std_max=0.02,verdicts=good|marginal); the result gains "
          "\"acceptance\" and the exit status says pass (0) or fail (3)"},
         [](O& o, V v) { o.accept = accept_argument(v); }},
        {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
    };
    const std::vector<cli::Option<O>> units = units_option_rows<O, units_of>(
        cli::lasting_text("unit of the input: one of " + unit_names() +
                          ". Checks the fitted field against Earth's; the autopilot exports need "
                          "uT, gauss or mG"));
    static const std::string driver_default =
        driver_default_text("the chip the file names (a \"# chip:\" line, as GET /samples writes)");
    const std::vector<cli::Option<O>> exports = export_option_rows<O, export_of>(driver_default);
    const auto named = [&rows](const char* name) {
      return std::find_if(rows.begin(), rows.end(),
                          [name](const cli::Option<O>& row) { return row.name == name; });
    };
    rows.insert(named("prior"), exports.begin(), exports.end());
    rows.insert(named("driver"), units.begin(), units.end());
    return rows;
  }();
  return table;
}

FitCommandOptions parse_arguments(int argc, char** argv) {
  FitCommandOptions options;
  const std::vector<std::string> operands = cli::parse(fit_options(), argc, argv, options);
  if (operands.size() > 1)
    throw cli::UsageError("more than one input file ('" + operands[0] + "', '" + operands[1] +
                          "')");
  if (!operands.empty()) options.input = operands[0];
  if (!options.help && operands.empty())
    throw cli::UsageError("no input file (give a FILE, or - for stdin)");
  if (options.low_memory && options.input == "-")
    throw cli::UsageError(
        "--low-memory reads FILE again for each pass of the fit, and stdin cannot be read again");
  if (options.low_memory && !options.prior.empty())
    throw cli::UsageError("--low-memory cannot be used with --prior (its fit holds the samples)");
  if (!options.prior.empty() && !options.shape_options.empty())
    throw cli::UsageError(options.shape_options.front() +
                          " does not apply with --prior: " + report::prior_keeps_shape_reason());
  // Refused, not dropped, as magcald's /result refuses ?driver= without an autopilot format: an
  // option the output does not use would read as if it had been taken.
  if (const std::string why = unused_export_options(options.format, options.export_options);
      !why.empty() && !options.help)
    throw cli::UsageError(why);
  if (const std::string why =
          report::export_options_problem(options.format, options.export_options);
      !why.empty() && !options.help)
    throw cli::UsageError("--" + why);
  return options;
}

// The prior from an earlier `magcal fit` (or /result) JSON (report::prior_from_json).
report::StoredPrior read_prior(const std::string& path) {
  const nlohmann::json j = nlohmann::json::parse(read_side_file("--prior", path), nullptr, false);
  // As verify's --calibration: a file that does not parse is not JSON, whatever it holds.
  if (j.is_discarded()) throw InputError("--prior " + path + ": not JSON");
  try {
    return report::prior_from_json(j);
  } catch (const std::invalid_argument& error) {
    throw InputError("--prior " + path + ": " + error.what());
  }
}

// The driver the exports take their frame from: the chip the file names ("# chip: ..." from GET
// /samples, any case), read through the driver table. Says on stderr, once, when a frame that
// depends on the driver is a guess: no --driver and a chip the file does not name, names as no
// driver knows it, or names only as magcald's default (a text device does not identify its
// chip, and no --chip named it); a chip no driver knows is said even when the frame needs none.
std::optional<report::Driver> export_chip(const FitCommandOptions& options,
                                          const input::SampleFile& file, const std::string& name) {
  const std::optional<report::Driver> chip = report::parse_driver(file.chip);
  const bool unknown_chip = !file.chip.empty() && !chip;
  if (options.export_options.driver ||
      !report::export_frame_depends_on_driver(options.format, options.export_options.external)) {
    if (unknown_chip)
      std::fprintf(stderr,
                   "magcal fit: %s: warning: the file names the chip '%s', not one of %s; the "
                   "result names no chip\n",
                   name.c_str(), file.chip.c_str(), report::driver_names().c_str());
    return chip;
  }
  const std::string guess =
      std::string("the ") + report::to_string(options.format) + " export is written in the " +
      report::to_string(chip.value_or(report::kDefaultDriver)) + " driver's frame, a guess: ";
  std::string why;
  if (unknown_chip) {
    why = "the file names the chip '" + file.chip + "', not one of the drivers";
  } else if (!chip) {
    why = "the file does not name its chip (GET /samples writes \"# chip: ...\")";
  } else if (chip_is_guess(file.chip_source)) {
    why = std::string("the file's chip ") +
          (file.chip_source == ChipSource::unrecorded
               ? "may be magcald's default: its session was saved by an older magcald, which "
                 "did not record whether --chip named it"
               : "is magcald's default, neither identified by the device nor named by --chip") +
          " (\"# chip: " + report::to_string(*chip) + " (" + to_string(file.chip_source) + ")\")";
  }
  if (!why.empty())
    std::fprintf(stderr, "magcal fit: %s: warning: %s%s; give --driver, one of %s\n", name.c_str(),
                 guess.c_str(), why.c_str(), report::driver_names().c_str());
  return chip;
}

int run(int argc, char** argv) {
  const FitCommandOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs((std::string(kFitUsageLine) + "\n\n" + kFitAbout + "\noptions:\n" +
                cli::options_help(fit_options()))
                   .c_str(),
               stdout);
    return 0;
  }
  std::optional<FileSamples> file_samples;  // --low-memory: the file, read again per pass
  const SampleInputOptions source{options.input, options.file, options.chip, options.fit.units};
  SampleInput in = read_sample_input({"magcal fit", "magcal fit -"}, source,
                                     options.low_memory ? &file_samples : nullptr);
  const std::string& name = in.name;
  input::SampleFile& file = in.file;
  fit::FitOptions fit_options = options.fit;
  fit_options.units = in.units;
  std::optional<report::StoredPrior> prior;
  if (!options.prior.empty()) {
    prior = read_prior(options.prior);
    // The prior's K maps its own unit: samples in another field unit are converted to it, as
    // verify converts them to its calibration's, and the result is in the prior's unit.
    if (to_side_file_units(file.samples, fit_options.units, prior->units, name,
                           "the prior (" + options.prior + ")"))
      fit_options.units = prior->units;
  }
  fit::FitOutcome outcome;
  if (prior) {
    outcome = fit::fit_with_prior(file.samples, prior->prior, fit_options);
  } else if (file_samples) {
    outcome = fit::fit_calibration(*file_samples, fit_options);  // throws if the file changed
  } else {
    outcome = fit::fit_calibration(file.samples, fit_options);
  }
  if (!outcome.ok()) {
    const fit::FitRefusal& refusal = *outcome.refusal;
    // An export's stdout is a file for the autopilot, as an export refusal's: only the JSON's
    // refusal is written there.
    if (options.format == report::ExportFormat::json)
      std::fputs((report::refusal_to_json(refusal).dump(2) + "\n").c_str(), stdout);
    std::fprintf(stderr, "magcal fit: %s: cannot calibrate (%s): %s\n", name.c_str(),
                 fit::to_string(refusal.code), refusal.message.c_str());
    return 1;
  }
  report::ResultContext context;
  context.input = in.counts;
  context.units = fit_options.units;
  if (const auto chip = export_chip(options, file, name)) {
    context.chip = report::to_string(*chip);
    context.chip_source = file.chip_source;
  }
  nlohmann::json result = report::result_to_json(*outcome.result, context);
  const bool passed = !options.accept || report_acceptance(result, *options.accept, "magcal fit");
  std::string text;
  try {
    text = report::render_export(result, options.format, options.export_options);
  } catch (const report::ExportRefused& refused) {
    std::fprintf(stderr, "magcal fit: %s: export refused (%s): %s\n", name.c_str(),
                 refused.code().c_str(), refused.what());
    return 1;
  }
  std::fwrite(text.data(), 1, text.size(), stdout);
  return passed ? 0 : 3;
}

}  // namespace

int run_fit_command(int argc, char** argv) {
  // Anything else thrown is a bug (e.g. report::NonFiniteValueError): say so rather than print
  // a doubtful result.
  return run_reporting_errors("magcal fit", kFitUsageLine,
                              "internal error: ", [&] { return run(argc, argv); });
}

}  // namespace magcal::programs
