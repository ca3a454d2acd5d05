// `magcal verify --calibration RESULT.json [options] FILE|-`: applies a stored calibration,
// unchanged, to the samples of a second rotation and prints the verification JSON. With
// --daemon, magcald does it (POST /verify) on a session it holds: magcal runs magcal-client for
// that (verify_daemon_command.cpp).
// Exit status: 0 verified (with --accept: passed), 1 the samples cannot verify anything,
// 2 a usage or input error, 3 fails --accept.
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>

#include "accept_option.hpp"
#include "commands.hpp"
#include "magcal/fit/verify.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/report/acceptance.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/verification.hpp"

namespace magcal::tools {
namespace {

constexpr const char* kVerifyUsage =
    "usage: magcal verify --calibration RESULT.json [options] FILE|-\n"
    "       magcal verify --daemon URL --calibration ID|latest [--session ID] [options]\n"
    "\n"
    "Applies the calibration of RESULT.json (a `magcal fit` or magcald result) unchanged to the\n"
    "samples in FILE (a second rotation of the same unit) and prints the verification JSON:\n"
    "the sphere of the calibrated samples, their residuals against the target field and their\n"
    "coverage. Exit status: 0 verified (with --accept: passed), 1 the samples cannot verify\n"
    "anything (the refusal JSON is printed), 2 a usage or input error, 3 fails --accept.\n"
    "With --daemon, magcald applies the calibration of session ID (or its newest fit) to the\n"
    "samples of --session ID (default: its current session) and judges them by its configured\n"
    "limits, overridden by --accept; the same exit statuses (3 also for its own limits).\n"
    "\n"
    "options:\n"
    "  --calibration F  the result JSON holding the calibration (required)\n"
    "  --accept FILE|k=v,...\n"
    "                   acceptance limits, as `magcal fit --accept`\n"
    "  --columns a,b,c  the three columns holding x,y,z (as `magcal fit`)\n"
    "  --skip-bad       skip malformed lines instead of failing\n"
    "  --daemon URL     ask magcald (e.g. http://127.0.0.1:8750) instead of reading a FILE\n"
    "  --session ID     with --daemon: the session whose samples are verified\n"
    "  --token-file F   with --daemon: bearer token, first line of F\n"
    "  -h, --help       this text\n";

struct UsageError {
  std::string message;
};

struct VerifyOptions {
  std::string calibration;
  std::optional<report::AcceptanceLimits> accept;
  input::SampleFileOptions file;
  std::string input;
  bool help = false;
};

VerifyOptions parse_arguments(int argc, char** argv) {
  VerifyOptions options;
  bool have_input = false;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "-" || arg.empty() || arg[0] != '-') {
      if (have_input) throw UsageError{"more than one input file"};
      options.input = arg;
      have_input = true;
      continue;
    }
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
    if (arg == "-h" || arg == "--help") {
      options.help = true;
    } else if (arg == "--calibration") {
      options.calibration = value();
    } else if (arg == "--accept") {
      try {
        options.accept = read_accept_option(value());
      } catch (const report::AcceptanceError& error) {
        throw UsageError{error.what()};
      }
    } else if (arg == "--columns") {
      try {
        options.file.columns = input::parse_column_list(value());
      } catch (const std::invalid_argument& error) {
        throw UsageError{error.what()};
      }
    } else if (arg == "--skip-bad") {
      options.file.skip_bad = true;
    } else if (arg == "--session" || arg == "--token-file") {
      throw UsageError{arg + " needs --daemon"};
    } else {
      throw UsageError{"unknown option '" + arg + "'"};
    }
  }
  if (options.help) return options;
  if (options.calibration.empty()) throw UsageError{"--calibration RESULT.json is required"};
  if (!have_input) throw UsageError{"no input file (give a FILE, or - for stdin)"};
  return options;
}

nlohmann::json read_result(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw UsageError{"cannot open '" + path + "': " + std::strerror(errno)};
  std::ostringstream text;
  text << in.rdbuf();
  nlohmann::json result = nlohmann::json::parse(text.str(), nullptr, false);
  if (result.is_discarded()) throw UsageError{path + ": not JSON"};
  return result;
}

int run(int argc, char** argv) {
  const VerifyOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs(kVerifyUsage, stdout);
    return 0;
  }
  const nlohmann::json stored = read_result(options.calibration);
  report::AppliedCalibration calibration;
  try {
    calibration = report::calibration_from_json(stored);
  } catch (const std::invalid_argument& error) {
    throw UsageError{options.calibration + ": " + error.what()};
  }
  const std::string name = options.input == "-" ? "stdin" : options.input;
  input::SampleFile file;
  try {
    if (options.input == "-") {
      file = input::read_sample_file(std::cin, options.file);
    } else {
      std::ifstream in(options.input);
      if (!in) throw UsageError{"cannot open '" + options.input + "': " + std::strerror(errno)};
      file = input::read_sample_file(in, options.file);
    }
  } catch (const input::SampleFileError& error) {
    throw UsageError{name + ": " + error.what()};
  }
  const fit::VerificationOutcome outcome =
      fit::verify_calibration(file.samples, calibration.K, calibration.b, calibration.target_field);
  if (!outcome.ok()) {
    std::fputs((report::verification_refusal_to_json(*outcome.refusal).dump(2) + "\n").c_str(),
               stdout);
    std::fprintf(stderr, "magcal verify: %s: cannot verify (%s): %s\n", name.c_str(),
                 outcome.refusal->code.c_str(), outcome.refusal->message.c_str());
    return 1;
  }
  nlohmann::json result = report::verification_to_json(*outcome.result, stored);
  result["calibration_source"] = {{"file", options.calibration}};
  const bool passed =
      !options.accept || report_acceptance(result, *options.accept, "magcal verify");
  std::fputs((result.dump(2) + "\n").c_str(), stdout);
  return passed ? 0 : 3;
}

}  // namespace

int run_verify_command(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const UsageError& error) {
    std::fprintf(stderr, "magcal verify: %s\n", error.message.c_str());
    return 2;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "magcal verify: internal error: %s\n", error.what());
    return 2;
  }
}

}  // namespace magcal::tools
