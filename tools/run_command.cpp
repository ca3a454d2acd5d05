// `magcal run --daemon URL [options]`: the rig client. Starts a session on magcald, shows its
// progress, stops on the condition or the timeout, fits, optionally verifies on a second
// rotation, writes an export, prints the result JSON.
// Exit status: 0 pass, 3 fail (acceptance), 1 could not fit or verify, 2 error (or Ctrl-C, after
// the session was stopped). With --until-pass, a unit that fails or cannot be fitted is turned
// again, up to --attempts times; the status is the last attempt's.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "daemon_client.hpp"

namespace magcal::tools {
namespace {

using nlohmann::json;

constexpr const char* kRunUsage =
    "usage: magcal run --daemon URL [options]\n"
    "\n"
    "Runs one unit on a rig: starts a session on magcald, shows progress, stops when coverage\n"
    "reaches --until-coverage (or at --timeout), fits, optionally verifies on a second\n"
    "rotation, writes an export and prints the result JSON (the verification JSON with\n"
    "--verify). Exit status: 0 pass, 3 fail (the result's acceptance), 1 could not fit or\n"
    "verify, 2 error; Ctrl-C stops the session and exits 2. With --until-pass the status is\n"
    "the last attempt's.\n"
    "\n"
    "options:\n"
    "  --daemon URL         e.g. http://127.0.0.1:8750 (required)\n"
    "  --token-file F       bearer token, first line of F\n"
    "  --label L            session label (e.g. the unit's serial number)\n"
    "  --until-coverage F   stop when coverage reaches F in (0, 1] (default 0.95)\n"
    "  --timeout S          stop a rotation after S seconds at the latest (default 120)\n"
    "  --fit-body JSON      body of POST /fit, e.g. '{\"acceptance\": {\"coverage_min\": 0.9}}'\n"
    "  --verify             after the fit, collect a second rotation and verify on it\n"
    "  --until-pass         when the unit fails (exit 3) or cannot be fitted (exit 1), turn\n"
    "                       it again: a new session, fit (and verification), until it passes\n"
    "  --attempts N         at most N attempts with --until-pass (default 3, 1 to 100)\n"
    "  --export c|ardupilot|px4 --output F\n"
    "                       write the result's export to F\n"
    "  --quiet              no progress\n"
    "  -h, --help           this text\n";

// Set by SIGINT/SIGTERM; the wait loop notices it within one poll.
std::atomic<bool> g_interrupted{false};
extern "C" void on_interrupt(int) {
  g_interrupted = true;
}

struct Failure {
  int exit_code;
  std::string message;
};

struct RunOptions {
  std::string daemon;
  std::optional<std::string> token;
  std::optional<std::string> label;
  double until_coverage = 0.95;
  double timeout_s = 120;
  json fit_body = json::object();
  bool verify = false;
  bool until_pass = false;
  int attempts = 3;  // with until_pass
  std::optional<std::string> export_format;
  std::optional<std::string> output;
  bool quiet = false;
  bool help = false;
};

double parse_number(const std::string& option, const std::string& text, double low, double high) {
  std::size_t used = 0;
  double value = 0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || text.empty() || !std::isfinite(value) || value < low || value > high)
    throw Failure{2, option + " '" + text + "' must be a number in (" + std::to_string(low) + ", " +
                         std::to_string(high) + "]"};
  return value;
}

RunOptions parse_arguments(int argc, char** argv) {
  RunOptions o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw Failure{2, arg + " needs a value"};
      return argv[++i];
    };
    if (arg == "-h" || arg == "--help") {
      o.help = true;
    } else if (arg == "--daemon") {
      o.daemon = value();
    } else if (arg == "--token-file") {
      o.token = read_token_file(value());
    } else if (arg == "--label") {
      o.label = value();
    } else if (arg == "--until-coverage") {
      o.until_coverage = parse_number(arg, value(), 0, 1);
    } else if (arg == "--timeout") {
      o.timeout_s = parse_number(arg, value(), 0, 7 * 86400);
    } else if (arg == "--fit-body") {
      o.fit_body = json::parse(value(), nullptr, false);
      if (!o.fit_body.is_object()) throw Failure{2, "--fit-body must be a JSON object"};
    } else if (arg == "--verify") {
      o.verify = true;
    } else if (arg == "--until-pass") {
      o.until_pass = true;
    } else if (arg == "--attempts") {
      const std::string text = value();
      const double n = parse_number(arg, text, 0, 100);
      if (n != std::floor(n)) throw Failure{2, "--attempts '" + text + "' must be an integer"};
      o.attempts = static_cast<int>(n);
    } else if (arg == "--export") {
      o.export_format = value();
      if (*o.export_format != "c" && *o.export_format != "ardupilot" && *o.export_format != "px4")
        throw Failure{2, "--export must be c, ardupilot or px4"};
    } else if (arg == "--output") {
      o.output = value();
    } else if (arg == "--quiet") {
      o.quiet = true;
    } else {
      throw Failure{2, "unknown option '" + arg + "'"};
    }
  }
  if (o.help) return o;
  if (o.daemon.empty()) throw Failure{2, "--daemon URL is required"};
  if (o.attempts < 1) throw Failure{2, "--attempts must be at least 1"};
  if (o.export_format.has_value() != o.output.has_value())
    throw Failure{2, "--export and --output go together"};
  return o;
}

// One rotation: start, show progress, stop at the condition or the timeout.
void collect(DaemonClient& daemon, const RunOptions& options, const char* what) {
  json start = {{"auto_stop_coverage", options.until_coverage}};
  if (options.label) start["label"] = *options.label;
  int status = 0;
  const json started = daemon.request_json("POST", "/start", start, &status);
  if (status != 201) throw Failure{2, std::string("POST /start: ") + error_text(started)};
  const bool tty = isatty(STDERR_FILENO) == 1;
  if (!options.quiet)
    std::fprintf(stderr, "%s: session %s: turn the unit through every direction\n", what,
                 started.value("id", "?").c_str());
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(std::lround(options.timeout_s * 1000));
  auto last_line = std::chrono::steady_clock::time_point{};
  while (true) {
    const json s = daemon.request_json("GET", "/status");
    const json session = s.value("session", json());
    const bool collecting = s.value("state", "") == "collecting";
    const double coverage = session.is_object()
                                ? session.value("coverage", json::object()).value("fraction", 0.0)
                                : 0.0;
    const std::uint64_t samples = session.is_object() ? session.value("samples", 0ULL) : 0;
    const auto now = std::chrono::steady_clock::now();
    if (!options.quiet && tty) {
      const int width = 30;
      const int filled = static_cast<int>(std::lround(coverage * width));
      std::fprintf(stderr, "\r[%-*s] %5.1f %% coverage, %llu samples ", width,
                   std::string(static_cast<std::size_t>(std::clamp(filled, 0, width)), '#').c_str(),
                   coverage * 100, static_cast<unsigned long long>(samples));
    } else if (!options.quiet && now - last_line >= std::chrono::seconds(1)) {
      std::fprintf(stderr, "coverage %.3f samples %llu\n", coverage,
                   static_cast<unsigned long long>(samples));
      last_line = now;
    }
    if (!collecting) break;  // stopped by the daemon (coverage reached, or a limit)
    if (g_interrupted || now >= deadline) {
      daemon.request("POST", "/stop");
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // poll period of the bar
  }
  if (!options.quiet && tty) std::fputc('\n', stderr);
  if (g_interrupted) throw Failure{2, "interrupted; the session was stopped"};
}

struct Attempt {
  int exit_code = 0;  // 0 pass, 3 fail, 1 could not fit or verify
  json reply;         // the result, verification or refusal JSON
};

// Names the failing checks on stderr; true when the reply passed (or was not judged).
bool report_acceptance(const json& reply) {
  if (!reply.contains("acceptance") || reply["acceptance"].value("pass", false)) return true;
  for (const json& check : reply["acceptance"]["checks"])
    if (!check.value("pass", false))
      std::fprintf(stderr, "magcal run: acceptance failed: %s (value %s, limit %s)\n",
                   check.value("name", "?").c_str(), check["value"].dump().c_str(),
                   check["limit"].dump().c_str());
  return false;
}

// One unit, once: a rotation, the fit, the export, optionally a second rotation and its
// verification. Throws Failure{2} for an error (which no new attempt mends).
Attempt attempt_once(DaemonClient& daemon, const RunOptions& options) {
  collect(daemon, options, "rotation 1");
  int status = 0;
  json result = daemon.request_json("POST", "/fit", options.fit_body, &status);
  if (status == 422) {
    std::fprintf(stderr, "magcal run: cannot calibrate: %s\n", error_text(result).c_str());
    return {1, result};
  }
  if (status != 200) throw Failure{2, "POST /fit: " + error_text(result)};
  if (options.export_format) {
    const auto [code, text] = daemon.request("GET", "/result?format=" + *options.export_format);
    if (code != 200) throw Failure{2, "GET /result: HTTP " + std::to_string(code)};
    std::ofstream out(*options.output);
    if (!(out << text)) throw Failure{2, "cannot write " + *options.output};
  }
  if (options.verify) {
    collect(daemon, options, "rotation 2 (verification)");
    json body = {{"calibration", "latest"}};
    if (options.fit_body.contains("acceptance"))
      body["acceptance"] = options.fit_body["acceptance"];
    result = daemon.request_json("POST", "/verify", body, &status);
    if (status == 422) {
      std::fprintf(stderr, "magcal run: cannot verify: %s\n", error_text(result).c_str());
      return {1, result};
    }
    if (status != 200) throw Failure{2, "POST /verify: " + error_text(result)};
  }
  return {report_acceptance(result) ? 0 : 3, result};
}

int run(int argc, char** argv) {
  const RunOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs(kRunUsage, stdout);
    return 0;
  }
  struct sigaction action = {};
  action.sa_handler = on_interrupt;
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);

  DaemonClient daemon(options.daemon, options.token);
  const int attempts = options.until_pass ? options.attempts : 1;
  Attempt last;
  for (int n = 1; n <= attempts; ++n) {
    last = attempt_once(daemon, options);
    if (last.exit_code == 0) {
      if (options.until_pass && !last.reply.contains("acceptance"))
        std::fprintf(stderr,
                     "magcal run: warning: no acceptance limits (none in magcald's config or "
                     "--fit-body): --until-pass took the first fit\n");
      break;
    }
    if (n < attempts && !options.quiet)
      std::fprintf(stderr, "magcal run: attempt %d of %d did not pass; turn the unit again\n", n,
                   attempts);
  }
  if (options.until_pass && !options.quiet && last.exit_code != 0)
    std::fprintf(stderr, "magcal run: no pass in %d attempts\n", attempts);
  std::fputs((last.reply.dump(2) + "\n").c_str(), stdout);
  return last.exit_code;
}

}  // namespace

int run_run_command(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const Failure& failure) {
    std::fprintf(stderr, "magcal run: %s\n", failure.message.c_str());
    return failure.exit_code;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "magcal run: %s\n", error.what());
    return 2;
  }
}

}  // namespace magcal::tools
