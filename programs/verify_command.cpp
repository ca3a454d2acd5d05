// `magcal verify --calibration RESULT.json [options] FILE|-`: applies a stored calibration,
// unchanged, to the samples of a second rotation and prints the verification JSON. With
// --daemon, magcald does it (POST /verify) on a session it holds: magcal runs magcal-client for
// that (verify_daemon_command.cpp).
// Exit status: 0 verified (with --accept: passed), 1 the samples cannot verify anything,
// 2 a usage or input error, 3 fails --accept, 4 the calibrated field is not the calibration's
// or a default limit fails.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <exception>
#include <optional>
#include <string>
#include <vector>

#include "accept_option.hpp"
#include "commands.hpp"
#include "input_error.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/fit/verify.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/report/acceptance.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"
#include "sample_input.hpp"
#include "verify_options.hpp"

namespace magcal::programs {
namespace {

constexpr const char* kVerifyUsageLine =
    "usage: magcal verify --calibration RESULT.json [options] FILE|-\n"
    "       magcal verify --daemon URL --calibration ID|latest [--session ID] [options]";

constexpr const char* kVerifyAboutStart =
    "Applies the calibration of RESULT.json (a `magcal fit` or magcald result) unchanged to the\n"
    "samples in FILE (a second rotation of the same unit) and prints the verification JSON:\n"
    "the sphere of the calibrated samples, their residuals against the target field and their\n"
    "coverage, judged by the default limits\n";

constexpr const char* kVerifyAboutRest =
    " (HIGH_RESIDUAL's poor level, a fraction of the\n"
    "target field: the calibrated samples' RMS distance from the calibration's own sphere, so a\n"
    "small turn verifies too, and their spread about their fitted sphere; a calibration of\n"
    "another unit, or from before this unit's iron changed, fails them) and --accept's limits\n"
    "over them: a limit --accept gives overrides its default, the other default stays (so\n"
    "coverage_min alone still checks the residuals); \"acceptance\" names the checks, a\n"
    "default's marked \"default\": true. Exit status: 0 verified (with --accept: passed),\n"
    "1 the samples cannot verify anything (the refusal JSON is printed), 2 a usage or input\n"
    "error, 3 fails --accept, 4 fails a default limit, or the calibrated samples' sphere or\n"
    "their mean radius is more than 2 times off the calibration's target field\n"
    "(\"field_mismatch\": samples of unknown unit most likely in another unit than the\n"
    "calibration; converted ones another unit's, or a wrong calibration). With --units,\n"
    "samples in uT, gauss or mG are converted to the calibration's unit; counts against a\n"
    "field unit is an input error. FILE is read as magcal fit reads it (see its --help): the\n"
    "same warnings on stderr, a file without samples the same input error, the lines\n"
    "--skip-bad skips (and a torn last line) counted in samples.skipped_lines, and samples at\n"
    "the chip's overflow marker left out, counted in samples.overflow, by its rule (--chip as\n"
    "there).\n"
    "With --daemon, magcald applies the calibration of session ID (or its newest fit) to the\n"
    "samples of --session ID (default: its current session) and judges them by the same\n"
    "default limits with its configured limits over them, --accept's over those; the same exit\n"
    "statuses (3 also for its own limits), 4 when its reply has \"field_mismatch\" (the same\n"
    "check, on the session's samples) or fails a default limit.\n";

// The default limits between the two are named from their one definition (report/).
std::string verify_about() {
  return std::string(kVerifyAboutStart) + default_verification_limits_text() + kVerifyAboutRest;
}

VerifyOptions parse_arguments(int argc, char** argv) {
  VerifyOptions options;
  const cli::Tokens tokens = cli::tokenize(
      std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc), verify_option_rows());
  for (const cli::Given& given : tokens.given)
    cli::apply(verify_options()[given.row], given.value, options);
  const std::vector<std::string>& operands = tokens.operands;
  if (options.help) return options;
  if (operands.size() > 1) throw cli::UsageError("more than one input file");
  if (options.calibration.empty()) throw cli::UsageError("--calibration RESULT.json is required");
  if (operands.empty()) throw cli::UsageError("no input file (give a FILE, or - for stdin)");
  options.input = operands[0];
  return options;
}

nlohmann::json read_result(const std::string& path) {
  nlohmann::json result =
      nlohmann::json::parse(read_side_file("--calibration", path), nullptr, false);
  if (result.is_discarded()) throw InputError(path + ": not JSON");
  return result;
}

int run(int argc, char** argv) {
  const VerifyOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs((std::string(kVerifyUsageLine) + "\n\n" + verify_about() + "\noptions:\n" +
                cli::options_help(verify_option_rows()))
                   .c_str(),
               stdout);
    return 0;
  }
  const nlohmann::json stored = read_result(options.calibration);
  report::AppliedCalibration calibration;
  try {
    calibration = report::calibration_from_json(stored);
  } catch (const std::invalid_argument& error) {
    throw InputError(options.calibration + ": " + error.what());
  }
  const SampleInputOptions source{options.input, options.file, options.chip, options.units};
  SampleInput in =
      read_sample_input({"magcal verify", "magcal verify --calibration RESULT.json -"}, source);
  const std::string& name = in.name;
  input::SampleFile& file = in.file;
  to_side_file_units(file.samples, in.units, calibration.units, name,
                     "the calibration (" + options.calibration + ")");
  const fit::VerificationOutcome outcome =
      fit::verify_calibration(file.samples, calibration.K, calibration.b, calibration.target_field);
  if (!outcome.ok()) {
    std::fputs((report::verification_refusal_to_json(*outcome.refusal).dump(2) + "\n").c_str(),
               stdout);
    std::fprintf(stderr, "magcal verify: %s: cannot verify (%s): %s\n", name.c_str(),
                 outcome.refusal->code.c_str(), outcome.refusal->message.c_str());
    return 1;
  }
  // Known, the samples' unit was the calibration's or converted to it: a mismatch is then no
  // unit to give.
  const bool units_known =
      in.units != report::Units::unknown && calibration.units != report::Units::unknown;
  nlohmann::json result =
      report::verification_to_json(*outcome.result, stored, in.counts, in.units);
  result["calibration_source"] = {{"file", options.calibration}};
  const bool mismatch = outcome.result->field_mismatch.has_value();
  // Without --accept the default limits judge, unless the field mismatch already says why.
  const bool judged = options.accept || !mismatch;
  const bool passed =
      !judged || report_acceptance(result,
                                   report::evaluate_verification_acceptance(
                                       result, options.accept.value_or(report::AcceptanceLimits{})),
                                   "magcal verify");
  std::fputs((result.dump(2) + "\n").c_str(), stdout);
  if (mismatch) {
    std::fprintf(stderr, "magcal verify: %s: %s; %s\n", name.c_str(),
                 result["field_mismatch"]["message"].get<std::string>().c_str(),
                 units_known ? "check that the calibration is this unit's, or calibrate it again "
                               "from a full rotation"
                             : "give the samples' unit with --units, or verify with samples in "
                               "the calibration's unit");
    return 4;
  }
  if (!passed && report::fails_default_limit(result["acceptance"])) {
    std::fprintf(stderr, "magcal verify: %s: not verified: %s\n", name.c_str(),
                 default_limits_failed_text().c_str());
    return 4;
  }
  return passed ? 0 : 3;
}

}  // namespace

int run_verify_command(int argc, char** argv) {
  return run_reporting_errors("magcal verify", kVerifyUsageLine,
                              "internal error: ", [&] { return run(argc, argv); });
}

}  // namespace magcal::programs
