// `magcal fit [options] FILE|-`: fit a calibration to a file of samples, print the result JSON
// (the same JSON as the daemon's /result) or an export of it on stdout.
// Exit status: 0 a result (any verdict; with --accept: passed), 1 a refusal, 2 a usage or input
// error, 3 a result that fails --accept.
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>

#include "accept_option.hpp"
#include "commands.hpp"
#include "magcal/fit/fit.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"

namespace magcal::tools {
namespace {

constexpr const char* kFitUsage =
    "usage: magcal fit [options] FILE|-\n"
    "\n"
    "Fits a magnetometer calibration C = K (m - b) to the samples in FILE (or stdin with '-')\n"
    "and prints the result JSON on stdout. Exit status: 0 a result (read quality.verdict:\n"
    "good, marginal or poor), 1 the data cannot determine a calibration (the refusal JSON is\n"
    "printed on stdout), 2 a usage or input error (named on stderr), 3 the result fails\n"
    "--accept (the failing checks are named on stderr).\n"
    "\n"
    "Input: one sample per line, numbers separated by commas and/or whitespace. Lines starting\n"
    "with '#', blank lines, metadata lines before the header (fewer than three numbers) and the\n"
    "header (a line without numbers) are skipped; a header naming magnetometer columns (mx,\n"
    "mag_x, magX, ...) selects them. Also read: Arduino serial-monitor timestamps\n"
    "('12:01:02.345 -> '), MotionCal 'Raw:' lines, JSON lines ({\"mx\": ..} or {\"mag\": [..]}),\n"
    "and gzip files (FILE ending in .gz).\n"
    "\n"
    "options:\n"
    "  --model M        auto (default: the richest model the data supports), offset (hard iron\n"
    "                   only), diagonal (axis-aligned ellipsoid) or full (general ellipsoid)\n"
    "  --form F         symmetric (default: K adds no rotation) or upper (upper-triangular K)\n"
    "  --field F        scale K so the calibrated field has magnitude F (default 1)\n"
    "  --columns a,b,c  the three columns holding x,y,z: 1-based indices or header names,\n"
    "                   e.g. --columns 4,5,6 or --columns mx,my,mz (default: the first three\n"
    "                   numeric columns)\n"
    "  --skip-bad       skip malformed lines (counted in samples.skipped_lines) instead of "
    "failing\n"
    "  --format X       json (default), c (C initialisers), ardupilot (COMPASS_* .param file)\n"
    "                   or px4 (param set CAL_MAG0_* lines)\n"
    "  --units U        unit of the input (also --input-units): counts, ut, gauss or mg.\n"
    "                   Checks the fitted field against Earth's; the autopilot exports need\n"
    "                   ut, gauss or mg\n"
    "  --driver D       ardupilot/px4: the autopilot driver whose frame to write for,\n"
    "                   hmc5883l (default) or qmc5883l\n"
    "  --external       ardupilot/px4: the compass is external (default internal)\n"
    "  --orient N       ardupilot/px4: ArduPilot Rotation value 0..37 (COMPASS_ORIENT /\n"
    "                   CAL_MAG0_ROT; internal: the board's orientation), default 0\n"
    "  --prior R.json   keep K from an earlier full calibration (its result JSON) and fit only\n"
    "                   b and the field scale: a quick re-check from a small rotation; a prior\n"
    "                   the samples no longer fit is reported (PRIOR_MISMATCH, poor)\n"
    "  --seed N         seed for the fit's random parts (default 1; same seed, same result)\n"
    "  --no-outlier-rejection\n"
    "                   use every sample (default: samples far off the ellipsoid are excluded\n"
    "                   and counted in samples.outliers)\n"
    "  --accept FILE|k=v,...\n"
    "                   acceptance limits (a file of key = value lines, or e.g.\n"
    "                   coverage_min=0.9,radius_std_max=0.02,verdicts=good|marginal); the\n"
    "                   result gains \"acceptance\" and the exit status says pass (0) or fail (3)\n"
    "  -h, --help       this text\n";

// A usage or input problem: printed on stderr, exit status 2.
struct UsageError {
  std::string message;
  bool about_arguments = false;  // the command line itself is wrong: point at --help
};

struct FitCommandOptions {
  fit::FitOptions fit;
  input::SampleFileOptions file;
  report::ExportFormat format = report::ExportFormat::json;
  report::ExportOptions export_options;
  std::optional<report::AcceptanceLimits> accept;
  std::string input;  // path, or "-" for stdin
  std::string prior;  // path of an earlier result JSON, empty for none
  bool help = false;
};

double parse_positive_number(const std::string& option, const std::string& text) {
  double value = 0;
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), last, value);
  if (text.empty() || ec != std::errc() || ptr != last || !std::isfinite(value) || value <= 0) {
    throw UsageError{option + " '" + text + "' is not a positive number"};
  }
  return value;
}

std::uint64_t parse_seed(const std::string& text) {
  std::uint64_t value = 0;
  const char* last = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), last, value);
  if (text.empty() || ec != std::errc() || ptr != last) {
    throw UsageError{"--seed '" + text + "' is not a non-negative integer"};
  }
  return value;
}

FitCommandOptions parse_arguments(int argc, char** argv) {
  FitCommandOptions options;
  bool have_input = false;
  bool options_ended = false;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (options_ended || arg == "-" || arg.empty() || arg[0] != '-') {
      if (have_input)
        throw UsageError{"more than one input file ('" + options.input + "', '" + arg + "')"};
      options.input = arg;
      have_input = true;
      continue;
    }
    if (arg == "--") {
      options_ended = true;
      continue;
    }
    // Options with a value accept both "--name value" and "--name=value".
    std::optional<std::string> inline_value;
    if (const auto eq = arg.find('='); eq != std::string::npos && arg.rfind("--", 0) == 0) {
      inline_value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
    }
    auto value = [&]() -> std::string {
      if (inline_value) return *inline_value;
      if (i + 1 >= argc) throw UsageError{arg + " needs a value"};
      return argv[++i];
    };
    auto no_value = [&]() {
      if (inline_value) throw UsageError{arg + " takes no value"};
    };
    if (arg == "-h" || arg == "--help") {
      no_value();
      options.help = true;
    } else if (arg == "--model") {
      const std::string text = value();
      const auto model = fit::parse_model(text);
      if (!model)
        throw UsageError{"--model '" + text + "' is not one of auto, offset, diagonal, full"};
      options.fit.model = *model;
    } else if (arg == "--form") {
      const std::string text = value();
      const auto form = fit::parse_form(text);
      if (!form) throw UsageError{"--form '" + text + "' is not one of symmetric, upper"};
      options.fit.form = *form;
    } else if (arg == "--field") {
      options.fit.field = parse_positive_number("--field", value());
      // As magcald's /fit: K scales with 1/field, and outside this a C float cannot hold it.
      if (*options.fit.field < 1e-3 || *options.fit.field > 1e6)
        throw UsageError{"--field must be from 0.001 to 1000000"};
    } else if (arg == "--columns") {
      try {
        options.file.columns = input::parse_column_list(value());
      } catch (const std::invalid_argument& error) {
        throw UsageError{error.what()};
      }
    } else if (arg == "--skip-bad") {
      no_value();
      options.file.skip_bad = true;
    } else if (arg == "--format") {
      const std::string text = value();
      const auto format = report::parse_export_format(text);
      if (!format)
        throw UsageError{"--format '" + text + "' is not one of json, c, ardupilot, px4"};
      options.format = *format;
    } else if (arg == "--driver" || arg == "--external" || arg == "--orient") {
      // The daemon's query parameters of the same names, parsed by the same function.
      std::string text = "true";
      if (arg == "--external")
        no_value();
      else
        text = value();
      try {
        report::set_export_option(options.export_options, arg.substr(2), text);
      } catch (const std::invalid_argument& error) {
        throw UsageError{std::string("--") + error.what()};
      }
    } else if (arg == "--units" || arg == "--input-units") {
      const std::string text = value();
      const auto units = report::parse_units(text);
      if (!units) throw UsageError{"--units '" + text + "' is not one of counts, ut, gauss, mg"};
      options.fit.units = *units;
    } else if (arg == "--prior") {
      options.prior = value();
      if (options.prior.empty()) throw UsageError{"--prior needs a file name"};
    } else if (arg == "--seed") {
      options.fit.seed = parse_seed(value());
    } else if (arg == "--accept") {
      try {
        options.accept = read_accept_option(value());
      } catch (const report::AcceptanceError& error) {
        throw UsageError{error.what()};
      }
    } else if (arg == "--no-outlier-rejection") {
      no_value();
      options.fit.reject_outliers = false;
    } else {
      throw UsageError{"unknown option '" + arg + "'"};
    }
  }
  if (!options.help && !have_input) throw UsageError{"no input file (give a FILE, or - for stdin)"};
  return options;
}

// The prior from an earlier `magcal fit` (or /result) JSON (report::prior_from_json).
report::StoredPrior read_prior(const std::string& path) {
  std::FILE* file = std::fopen(path.c_str(), "rb");
  if (file == nullptr)
    throw UsageError{"--prior: cannot open '" + path + "': " + std::strerror(errno)};
  std::string text;
  char chunk[1 << 14];
  std::size_t got = 0;
  while ((got = std::fread(chunk, 1, sizeof chunk, file)) > 0) text.append(chunk, got);
  std::fclose(file);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  try {
    return report::prior_from_json(j);
  } catch (const std::invalid_argument& error) {
    throw UsageError{"--prior " + path + ": " + error.what()};
  }
}

input::SampleFile read_input(const FitCommandOptions& options) {
  if (options.input == "-") return input::read_sample_file(std::cin, options.file);
  return input::read_sample_path(options.input, options.file);
}

int run(int argc, char** argv) {
  FitCommandOptions options;
  try {
    options = parse_arguments(argc, argv);
  } catch (UsageError& error) {
    error.about_arguments = true;
    throw;
  }
  if (options.help) {
    std::fputs(kFitUsage, stdout);
    return 0;
  }
  const std::string name = options.input == "-" ? "stdin" : options.input;
  input::SampleFile file;
  try {
    file = read_input(options);
  } catch (const input::SampleFileError& error) {
    throw UsageError{name + ": " + error.what()};
  }
  if (file.samples.empty()) {
    throw UsageError{name + ": no samples" +
                     (file.skipped_lines > 0
                          ? " (all " + std::to_string(file.skipped_lines) + " data lines were bad)"
                          : std::string(" (the file is empty or holds only comments)"))};
  }

  for (const std::string& warning : file.warnings) {
    std::fprintf(stderr, "magcal fit: %s: warning: %s\n", name.c_str(), warning.c_str());
  }
  std::optional<report::StoredPrior> prior;
  if (!options.prior.empty()) {
    prior = read_prior(options.prior);
    // The prior's K maps its own unit: samples in another unit would fit a scaled field.
    if (prior->units != report::Units::unknown && options.fit.units != report::Units::unknown &&
        prior->units != options.fit.units)
      throw UsageError{"--prior " + options.prior + " is in " + report::to_string(prior->units) +
                       ", the samples in " + report::to_string(options.fit.units)};
  }
  const fit::FitOutcome outcome = prior
                                      ? fit::fit_with_prior(file.samples, prior->prior, options.fit)
                                      : fit::fit_calibration(file.samples, options.fit);
  if (!outcome.ok()) {
    const fit::FitRefusal& refusal = *outcome.refusal;
    std::fputs((report::refusal_to_json(refusal).dump(2) + "\n").c_str(), stdout);
    std::fprintf(stderr, "magcal fit: %s: cannot calibrate (%s): %s\n", name.c_str(),
                 fit::to_string(refusal.code), refusal.message.c_str());
    return 1;
  }
  report::ResultContext context;
  context.skipped_lines = file.skipped_lines;
  context.units = options.fit.units;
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
  std::ios::sync_with_stdio(false);  // stdin input: iostream need not share C stdio's buffer
  try {
    return run(argc, argv);
  } catch (const UsageError& error) {
    std::fprintf(stderr, "magcal fit: %s\n", error.message.c_str());
    if (error.about_arguments) std::fputs("`magcal fit --help` lists the options.\n", stderr);
    return 2;
  } catch (const std::exception& error) {
    // A bug (e.g. report::NonFiniteValueError): say so rather than print a doubtful result.
    std::fprintf(stderr, "magcal fit: internal error: %s\n", error.what());
    return 2;
  }
}

}  // namespace magcal::tools
