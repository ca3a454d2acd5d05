// `magcal verify --daemon URL --calibration ID|latest [--session ID] [--token-file F]
// [--accept FILE|k=v,...]`, in magcal-client: magcald applies a stored calibration to a session
// it holds (POST /verify) and judges it by its limits, overridden by --accept's.
// Exit status as `magcal verify`: 0 verified (passed), 1 cannot verify, 2 usage or a request
// refused, 3 fails its limits.
#include <cstdio>
#include <optional>
#include <string>

#include "accept_option.hpp"
#include "commands.hpp"
#include "daemon_client.hpp"
#include "magcal/report/acceptance.hpp"

namespace magcal::tools {
namespace {

struct UsageError {
  std::string message;
};

struct DaemonVerifyOptions {
  std::string daemon;  // URL
  std::string calibration;
  std::optional<std::string> session;
  std::optional<std::string> token;
  std::optional<report::AcceptanceLimits> accept;
  bool help = false;
};

DaemonVerifyOptions parse_arguments(int argc, char** argv) {
  DaemonVerifyOptions options;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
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
    } else if (arg == "--daemon") {
      options.daemon = value();
    } else if (arg == "--calibration") {
      options.calibration = value();
    } else if (arg == "--session") {
      options.session = value();
    } else if (arg == "--token-file") {
      try {
        options.token = read_token_file(value());
      } catch (const DaemonError& error) {
        throw UsageError{error.what()};
      }
    } else if (arg == "--accept") {
      try {
        options.accept = read_accept_option(value());
      } catch (const report::AcceptanceError& error) {
        throw UsageError{error.what()};
      }
    } else if (arg.empty() || arg[0] != '-' || arg == "-") {
      throw UsageError{"--daemon verifies a session of magcald, not a FILE ('" + arg + "')"};
    } else {
      throw UsageError{"unknown option '" + arg +
                       "' with --daemon (see magcal verify --help without --daemon)"};
    }
  }
  if (options.help) return options;
  if (options.calibration.empty())
    throw UsageError{"--calibration ID|latest is required (the session whose fit is applied)"};
  return options;
}

int run(int argc, char** argv) {
  const DaemonVerifyOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs(
        "usage: magcal verify --daemon URL --calibration ID|latest [--session ID]\n"
        "                     [--token-file F] [--accept FILE|k=v,...]\n"
        "magcald applies the fit of session ID (or its newest) to the samples of --session\n"
        "(default: its current session). `magcal verify --help` has the whole text.\n",
        stdout);
    return 0;
  }
  nlohmann::json body = {{"calibration", options.calibration}};
  if (options.session) body["session"] = *options.session;
  if (options.accept) body["acceptance"] = report::acceptance_limits_json(*options.accept);
  DaemonClient daemon(options.daemon, options.token);
  int status = 0;
  const nlohmann::json reply = daemon.request_json("POST", "/verify", body, &status);
  if (status == 422) {
    std::fputs((reply.dump(2) + "\n").c_str(), stdout);
    std::fprintf(stderr, "magcal verify: cannot verify: %s\n", error_text(reply).c_str());
    return 1;
  }
  if (status != 200) throw UsageError{"POST /verify: " + error_text(reply)};
  std::fputs((reply.dump(2) + "\n").c_str(), stdout);
  if (!reply.contains("acceptance") || reply["acceptance"].value("pass", false)) return 0;
  for (const nlohmann::json& check : reply["acceptance"]["checks"])
    if (!check.value("pass", false))
      std::fprintf(stderr, "magcal verify: acceptance failed: %s (value %s, limit %s)\n",
                   check.value("name", "?").c_str(), check["value"].dump().c_str(),
                   check["limit"].dump().c_str());
  return 3;
}

}  // namespace

int run_verify_daemon_command(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const UsageError& error) {
    std::fprintf(stderr, "magcal verify: %s\n", error.message.c_str());
    return 2;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "magcal verify: %s\n", error.what());
    return 2;
  }
}

}  // namespace magcal::tools
