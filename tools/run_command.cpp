// `magcal run --daemon URL [options]`: the rig client. Starts a session on magcald, shows its
// progress, stops on the condition or the timeout, fits, optionally verifies on a second
// rotation, writes an export, prints the result JSON.
// Exit status: 0 pass, 3 fail (acceptance), 1 could not fit or verify, 2 error (or Ctrl-C, after
// the session was stopped).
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

#include <httplib.h>

#include <nlohmann/json.hpp>

#include "commands.hpp"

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
    "verify, 2 error; Ctrl-C stops the session and exits 2.\n"
    "\n"
    "options:\n"
    "  --daemon URL         e.g. http://127.0.0.1:8750 (required)\n"
    "  --token-file F       bearer token, first line of F\n"
    "  --label L            session label (e.g. the unit's serial number)\n"
    "  --until-coverage F   stop when coverage reaches F in (0, 1] (default 0.95)\n"
    "  --timeout S          stop a rotation after S seconds at the latest (default 120)\n"
    "  --fit-body JSON      body of POST /fit, e.g. '{\"acceptance\": {\"coverage_min\": 0.9}}'\n"
    "  --verify             after the fit, collect a second rotation and verify on it\n"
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

std::string read_token(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line) || line.empty())
    throw Failure{2, "--token-file " + path + ": cannot read a token (first line, non-empty)"};
  return line;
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
      o.token = read_token(value());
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
  if (o.export_format.has_value() != o.output.has_value())
    throw Failure{2, "--export and --output go together"};
  return o;
}

class Daemon {
 public:
  explicit Daemon(const RunOptions& options) : client_(options.daemon) {
    if (!client_.is_valid()) throw Failure{2, "--daemon '" + options.daemon + "' is not a URL"};
    client_.set_connection_timeout(5);
    // A fit of a long session takes a while on a loaded rig computer.
    client_.set_read_timeout(60);
    if (options.token) client_.set_bearer_token_auth(options.token->c_str());
    daemon_ = options.daemon;
  }

  // The reply; throws Failure{2} when the daemon cannot be reached.
  std::pair<int, std::string> request(const char* method, const std::string& path,
                                      const json& body = nullptr) {
    httplib::Result result =
        std::string(method) == "GET"
            ? client_.Get(path)
            : client_.Post(path, body.is_null() ? "" : body.dump(), "application/json");
    if (!result)
      throw Failure{2, "cannot reach magcald at " + daemon_ + " (" + std::string(method) + " " +
                           path + ": " + httplib::to_string(result.error()) + ")"};
    return {result->status, result->body};
  }

  json request_json(const char* method, const std::string& path, const json& body = nullptr,
                    int* status = nullptr) {
    const auto [code, text] = request(method, path, body);
    if (status != nullptr) *status = code;
    json parsed = json::parse(text, nullptr, false);
    if (parsed.is_discarded())
      throw Failure{2, std::string(method) + " " + path + ": reply is not JSON"};
    return parsed;
  }

 private:
  httplib::Client client_;
  std::string daemon_;
};

std::string error_text(const json& reply) {
  if (reply.contains("error") && reply["error"].is_object())
    return reply["error"].value("code", "?") + ": " + reply["error"].value("message", "");
  return reply.dump();
}

// One rotation: start, show progress, stop at the condition or the timeout.
void collect(Daemon& daemon, const RunOptions& options, const char* what) {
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

  Daemon daemon(options);
  collect(daemon, options, "rotation 1");
  int status = 0;
  json result = daemon.request_json("POST", "/fit", options.fit_body, &status);
  if (status == 422) {
    std::fputs((result.dump(2) + "\n").c_str(), stdout);
    throw Failure{1, "cannot calibrate: " + error_text(result)};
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
      std::fputs((result.dump(2) + "\n").c_str(), stdout);
      throw Failure{1, "cannot verify: " + error_text(result)};
    }
    if (status != 200) throw Failure{2, "POST /verify: " + error_text(result)};
  }
  std::fputs((result.dump(2) + "\n").c_str(), stdout);
  if (result.contains("acceptance") && !result["acceptance"].value("pass", false)) {
    for (const json& check : result["acceptance"]["checks"])
      if (!check.value("pass", false))
        std::fprintf(stderr, "magcal run: acceptance failed: %s (value %s, limit %s)\n",
                     check.value("name", "?").c_str(), check["value"].dump().c_str(),
                     check["limit"].dump().c_str());
    return 3;
  }
  return 0;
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
