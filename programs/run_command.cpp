// `magcal run --daemon URL [options]`: the rig client. Starts a session on magcald, shows its
// progress, stops on the condition or the timeout, fits, optionally verifies on a second
// rotation, prints the result JSON and, on a pass only, writes an export.
// Exit status: 0 pass, 3 fail (acceptance; with no limits set, a poor verdict), 1 not completed
// (a rotation ended by anything but its coverage target or --timeout), could not fit or verify,
// or the export refused, 2 error (or Ctrl-C, after the session was stopped). With --until-pass,
// a unit that fails or is not completed is turned again, up to --attempts times; the status is
// the last attempt's. A refusal of the fit, the verification or the export that no rotation can
// change (report's refusal tables) ends the run at once.
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "daemon_client.hpp"
#include "export_option_rows.hpp"
#include "magcal/cli/daemon_rows.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/report/acceptance.hpp"
#include "magcal/report/fit_request.hpp"
#include "magcal/report/report.hpp"
#include "magcal/report/start_request.hpp"
#include "magcal/web/json_text.hpp"

namespace magcal::programs {
namespace {

using nlohmann::json;

constexpr const char* kRunUsageLine = "usage: magcal run --daemon URL [options]";

constexpr const char* kRunAbout =
    "Runs one unit on a rig: starts a session on magcald, shows progress, stops when coverage\n"
    "reaches --until-coverage (or at --timeout), fits, optionally verifies on a second\n"
    "rotation and prints the result JSON (the verification JSON with --verify); on a pass, it\n"
    "writes the export to --output (a file of an earlier run is left as it was otherwise).\n"
    "Before any session starts, an --output whose directory this user cannot write is a usage\n"
    "error; a write that fails at the end names the passed unit's session and the\n"
    "GET /sessions/ID/result?format=... that serves its export.\n"
    "What passes: the result's acceptance, from magcald's [acceptance] config and --fit-body's\n"
    "\"acceptance\" (key by key); with --verify, verdicts is judged on the fit, the other\n"
    "limits on the verification, over its default limits (magcal verify's). With no limits\n"
    "set in either, any fit whose verdict is not poor passes, however short the rotation\n"
    "(--timeout cuts it): a rig sets at least coverage_min. With --verify, a field_mismatch\n"
    "(the second rotation's calibrated field more than 2 times off the target: most likely\n"
    "samples in another unit) fails, limits or none, the reason on stderr.\n"
    "A device that goes away mid-rotation (disconnected or stale in /status) is said at once,\n"
    "in device.error's words, --quiet or not; the run waits for it until --timeout (a bridge\n"
    "plugged back in resumes the session), says when it is back, and at the end how many\n"
    "seconds the rotation went without it; the fit has only the samples that came.\n"
    "Exit status: 0 pass, 3 fail (the acceptance, or without limits a poor verdict), 1 not\n"
    "completed (the session was stopped by something other than the coverage target or\n"
    "--timeout: another client's /stop, a daemon restart or max_samples), could not fit or\n"
    "verify, or the export refused (the daemon's code on stderr); 2 error; Ctrl-C, SIGTERM or\n"
    "a hang-up (SIGHUP, SIGPIPE) stops the session and exits 2. With --until-pass the status\n"
    "is the last attempt's; a refusal of the fit, the verification or the export that does\n"
    "not depend on the samples (the setup's: an option, the prior, the units)\n"
    "ends the run at once, exit 1:";

// Set by SIGINT, SIGTERM, SIGHUP (the ssh link or terminal dropped) and SIGPIPE (the reader of
// the run's output went away): the wait loop notices it within one poll and stops the session,
// which would otherwise hold the rig until its duration_s.
const int kStopSignals[] = {SIGINT, SIGTERM, SIGHUP, SIGPIPE};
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
  std::optional<int> attempts;  // given only with until_pass; kDefaultAttempts when not given
  std::optional<std::string> export_format;
  report::ExportOptions export_options;  // --driver, --external, --orient
  std::optional<std::string> output;
  bool quiet = false;
  bool help = false;
};

// The session's duration_s is the run's --timeout and this: magcald stops a session whose run
// was killed (SIGKILL, a crash) by itself, while the margin leaves a live run's own /stop first.
constexpr int kDurationMarginS = 5;

// Attempts of --until-pass when --attempts is not given.
constexpr int kDefaultAttempts = 3;

// The whole of `text` as a finite number, or nullopt.
std::optional<double> finite_number(const std::string& text) {
  std::size_t used = 0;
  double value = 0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    return std::nullopt;
  }
  if (used != text.size() || text.empty() || !std::isfinite(value)) return std::nullopt;
  return value;
}

// A number in (low, high].
double parse_number(const std::string& text, double low, double high) {
  const std::optional<double> value = finite_number(text);
  if (!value || *value <= low || *value > high) {
    std::ostringstream range;
    range << "must be a number in (" << low << ", " << high << "]";
    throw std::invalid_argument(range.str());
  }
  return *value;
}

// Every option of `magcal run`: the parser and --help both come from this table.
report::ExportOptions& export_of(RunOptions& options) {
  return options.export_options;
}

const std::vector<cli::Option<RunOptions>>& run_options() {
  using O = RunOptions;
  using V = const std::string&;
  // The rows up to --export, the export rows `magcal fit` has, then the rest.
  static const std::vector<cli::Option<O>> table = [] {
    static const std::string attempts_default = std::to_string(kDefaultAttempts);
    static const std::string timeout_help =
        "stop a rotation after S seconds at the latest; the session's duration_s is S + " +
        std::to_string(kDurationMarginS) + ", so magcald stops it by itself if this run is killed";
    std::vector<cli::Option<O>> rows = {
        cli::daemon_url_row<O>(),
        cli::token_file_row<O, token_argument>(),
        {{"label", "L", "", "session label (e.g. the unit's serial number)"},
         [](O& o, V v) {
           if (!report::valid_label(v))
             throw std::invalid_argument("is not " + report::label_rule());
           o.label = v;
         }},
        {{"until-coverage", "F", "0.95", "stop when coverage reaches F in (0, 1]"},
         [](O& o, V v) {
           const std::optional<double> value = finite_number(v);
           if (!value || !report::valid_auto_stop_coverage(*value))
             throw std::invalid_argument("is not " + report::auto_stop_coverage_rule());
           o.until_coverage = *value;
         }},
        {{"timeout", "S", "120", timeout_help},
         [](O& o, V v) { o.timeout_s = parse_number(v, 0, report::kMaxSessionDurationS); }},
        {{"fit-body", "JSON", "",
          "body of POST /fit, e.g. '{\"acceptance\": {\"coverage_min\": 0.9}}'"},
         [](O& o, V v) {
           // Read as the daemon reads a body, so a key given twice is refused here too.
           web::ParsedJson parsed = web::parse_json_text(v);
           if (!parsed.error.empty()) throw std::invalid_argument(parsed.error);
           o.fit_body = std::move(parsed.value);
           if (!o.fit_body.is_object()) throw std::invalid_argument("is not a JSON object");
           // The daemon's own reading of the body and of its limits, here rather than after a
           // whole rotation.
           try {
             report::parse_fit_request(o.fit_body);
           } catch (const report::FitRequestError& error) {
             throw std::invalid_argument(std::string("is refused by POST /fit: ") + error.what());
           }
           if (o.fit_body.contains("acceptance") && !o.fit_body["acceptance"].is_null()) {
             try {
               report::merge_acceptance_json({}, o.fit_body["acceptance"]);
             } catch (const report::AcceptanceError& error) {
               throw std::invalid_argument(std::string("has a bad limit: ") + error.what());
             }
           }
         }},
        {{"verify", "", "", "after the fit, collect a second rotation and verify on it"},
         [](O& o, V) { o.verify = true; }},
        {{"until-pass", "", "",
          "when the unit fails (exit 3) or is not completed or cannot be fitted (exit 1), turn "
          "it again: a new session, fit (and verification), until it passes"},
         [](O& o, V) { o.until_pass = true; }},
        {{"attempts", "N", attempts_default,
          "at most N attempts with --until-pass (only with it), 1 to 100"},
         [](O& o, V v) {
           const double n = parse_number(v, 0, 100);
           if (n != std::floor(n) || n < 1)
             throw std::invalid_argument("is not an integer 1 to 100");
           o.attempts = static_cast<int>(n);
         }},
        {{"export", "c|ardupilot|px4", "", "on a pass, write the result's export to --output"},
         [](O& o, V v) {
           const auto format = report::parse_export_format(v);
           if (!format || *format == report::ExportFormat::json)
             throw std::invalid_argument("is not one of " +
                                         report::export_format_names({report::ExportFormat::json}));
           o.export_format = v;
         }},
        {{"output", "F", "",
          "the file --export writes, only when the run passes (written whole, then renamed)"},
         [](O& o, V v) { o.output = v; }},
        {{"quiet", "", "", "no progress"}, [](O& o, V) { o.quiet = true; }},
        {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
    };
    // The daemon's export takes the chip its fit names, its device's, when no driver is given.
    static const std::string driver_default = driver_default_text("the daemon's chip");
    const std::vector<cli::Option<O>> exports = export_option_rows<O, export_of>(driver_default);
    const auto at = std::find_if(rows.begin(), rows.end(),
                                 [](const cli::Option<O>& row) { return row.name == "output"; });
    rows.insert(at, exports.begin(), exports.end());
    return rows;
  }();
  return table;
}

RunOptions parse_arguments(int argc, char** argv) {
  RunOptions o;
  const std::vector<std::string> operands = cli::parse(run_options(), argc, argv, o);
  if (o.help) return o;
  if (!operands.empty()) throw cli::UsageError("unexpected argument '" + operands[0] + "'");
  if (o.daemon.empty()) throw cli::UsageError("--daemon URL is required");
  // The options that mean something only beside another: said, not ignored.
  if (o.export_format.has_value() != o.output.has_value())
    throw cli::UsageError("--export and --output go together");
  if (o.attempts && !o.until_pass)
    throw cli::UsageError("--attempts applies only with --until-pass, which is not given");
  // Refused here, not after a whole rotation by the daemon's 400 for the export.
  const auto format =
      o.export_format ? report::parse_export_format(*o.export_format) : std::nullopt;
  if (const std::string why = unused_export_options(format, o.export_options); !why.empty())
    throw cli::UsageError(why);
  if (format) {
    if (const std::string why = report::export_options_problem(*format, o.export_options);
        !why.empty())
      throw cli::UsageError("--" + why);
  }
  return o;
}

// Refuses an --output whose directory this user cannot write, before a rotation: found only at
// the end, the unit would be turned, fitted and passed for nothing. A file is created there and
// removed, as the write will (a temporary file beside it, renamed over it).
void check_output_writable(const std::string& path) {
  std::error_code error;
  if (std::filesystem::is_directory(path, error))
    throw cli::UsageError("--output " + path + " is a directory");
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  const std::string dir = parent.empty() ? std::string(".") : parent.string();
  std::string probe = (std::filesystem::path(dir) / ".magcal-run-probe-XXXXXX").string();
  const int fd = mkstemp(probe.data());
  if (fd < 0)
    throw cli::UsageError("--output " + path + ": cannot write in " + dir + ": " +
                          std::strerror(errno));
  close(fd);
  unlink(probe.c_str());
}

// How a rotation ended. Only the run's own ends complete one: the coverage target (the daemon's
// auto-stop, which the run asked for) or --timeout (the run's /stop, or the session's duration_s
// it set). A session stopped by anything else (another client's /stop, a restart, max_samples)
// or replaced by another is not this run's rotation, and its samples are not fitted.
struct RotationEnd {
  bool completed = false;
  bool timed_out = false;  // completed by --timeout, short of --until-coverage
  std::string why;         // when not completed: what stopped it
  json session;            // the session object last seen
};

// Says, even with --quiet, that the timeout ended `what` short of --until-coverage, with the
// coverage that judges it: that of `judged`, the fit (or verification) of its samples, which
// LOW_COVERAGE and coverage_min read; the session's, named by its source, when there is none
// (the fit was refused). The fit that follows a short rotation has less to go on.
void say_timed_out(const char* what, const RunOptions& options, const RotationEnd& end,
                   const json& judged) {
  if (!end.timed_out) return;
  const json* coverage = judged.is_object() && judged.contains("coverage") &&
                                 judged["coverage"].is_object() &&
                                 judged["coverage"].contains("fraction")
                             ? &judged["coverage"]
                             : nullptr;
  const char* whose = "the fit's";
  std::string note;
  if (judged.is_object() && judged.contains("calibration_source")) whose = "the verification's";
  if (coverage == nullptr) {
    const json& session = end.session;
    coverage = session.is_object() && session.contains("coverage") ? &session["coverage"] : nullptr;
    whose = "the session's";
    const std::string source = coverage != nullptr && coverage->is_object()
                                   ? coverage->value("source", std::string("?"))
                                   : std::string("?");
    note = " (" + source + "; no fit of this rotation judged it)";
  }
  const double fraction =
      coverage != nullptr && coverage->is_object() ? coverage->value("fraction", 0.0) : 0.0;
  std::fprintf(stderr,
               "magcal run: %s: the timeout (%g s) stopped the rotation short of "
               "--until-coverage %g; %s coverage %.2f%s, the figure coverage_min reads\n",
               what, options.timeout_s, options.until_coverage, whose, fraction, note.c_str());
}

// Why /status's `device` gives the session no samples: "" while it is connected, sends readings
// and is not stale, else the state and device.error's words ("disconnected: end of file (device
// gone)").
std::string device_gone(const json& device) {
  if (!device.is_object()) return "";
  const json error = device.value("error", json());
  const std::string words = error.is_string() ? error.get<std::string>() : std::string();
  if (!device.value("connected", true)) {
    // The daemon's words may start with the state already ("disconnected: end of file").
    if (words.rfind("disconnected", 0) == 0) return words;
    return "disconnected" + (words.empty() ? std::string() : ": " + words);
  }
  // Heartbeats in place of readings: the bridge is alive (not stale), its sensor is not there.
  if (device.value("sensor", "") == "none")
    return "without its sensor (the bridge sends heartbeats, no readings: check the sensor's "
           "wiring)";
  if (device.value("stale", false)) {
    std::ostringstream why;
    why << "silent";
    const json age = device.value("last_frame_age_s", json());
    if (age.is_number())
      why << " (no frame for " << std::fixed << std::setprecision(1) << age.get<double>() << " s)";
    if (!words.empty()) why << ": " << words;
    return why.str();
  }
  return "";
}

// The device's absences during one rotation, as the polls saw them. The run keeps waiting
// through one until its timeout, as a bridge plugged back in resumes the session, and says at
// the end how long the rotation went without it.
struct DeviceAbsence {
  using Clock = std::chrono::steady_clock;
  std::string why;          // the current absence's reason, "" while the device is there
  std::string first_why;    // the first absence's, for the summary
  Clock::time_point since;  // when the current absence was first seen
  Clock::duration total{};  // the absences that ended
  Clock::duration gone(Clock::time_point now) const {
    return total + (why.empty() ? Clock::duration{} : now - since);
  }
};

double seconds(std::chrono::steady_clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

// One rotation: start, show progress, stop at the condition or the timeout.
RotationEnd collect(DaemonClient& daemon, const RunOptions& options, const char* what) {
  json start = {
      {"auto_stop_coverage", options.until_coverage},
      {"duration_s", std::min(options.timeout_s + kDurationMarginS, report::kMaxSessionDurationS)}};
  if (options.label) start["label"] = *options.label;
  int status = 0;
  const json started = daemon.request_json("POST", "/start", start, &status);
  if (status != 201) throw Failure{2, std::string("POST /start: ") + error_text(started)};
  const std::string id = started.value("id", "");
  const bool tty = isatty(STDERR_FILENO) == 1;
  if (!options.quiet)
    std::fprintf(stderr, "%s: session %s: turn the unit through every direction\n", what,
                 id.c_str());
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::milliseconds(std::lround(options.timeout_s * 1000));
  auto last_line = std::chrono::steady_clock::time_point{};
  RotationEnd end;
  DeviceAbsence absence;
  bool unreachable_said = false;
  while (true) {
    json s;
    try {
      s = daemon.request_json("GET", "/status");
    } catch (const DaemonError& error) {
      // A daemon restarting is away for a moment: keep asking until the deadline, then judge
      // the session it comes back with.
      if (g_interrupted || std::chrono::steady_clock::now() >= deadline) throw;
      if (!unreachable_said)
        std::fprintf(stderr, "magcal run: %s: %s; asking again\n", what, error.what());
      unreachable_said = true;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      continue;
    }
    const json session = s.value("session", json());
    const bool ours = session.is_object() && session.value("id", "") == id;
    if (ours) end.session = session;
    const bool collecting = ours && session.value("state", "") == "collecting";
    const double coverage =
        ours ? session.value("coverage", json::object()).value("fraction", 0.0) : 0.0;
    const std::uint64_t samples = ours ? session.value("samples", 0ULL) : 0;
    const auto now = std::chrono::steady_clock::now();
    // Said as soon as a poll sees it, --quiet or not: the bar alone would only stand still.
    const std::string gone = collecting ? device_gone(s.value("device", json())) : absence.why;
    if (gone != absence.why) {
      const bool was_gone = !absence.why.empty();
      // The kind is the first word (disconnected, silent): its details change poll by poll.
      const bool kind_changed = gone.substr(0, gone.find_first_of(" :")) !=
                                absence.why.substr(0, absence.why.find_first_of(" :"));
      if (!options.quiet && tty && (gone.empty() || !was_gone || kind_changed))
        std::fputc('\n', stderr);
      if (gone.empty()) {
        absence.total += now - absence.since;
        std::fprintf(stderr, "magcal run: %s: the device is back after %.1f s; collecting\n", what,
                     seconds(now - absence.since));
      } else if (!was_gone || kind_changed) {
        std::fprintf(stderr,
                     "magcal run: %s: the device is %s; waiting for it until the timeout (%.0f s "
                     "left)\n",
                     what, gone.c_str(), std::max(0.0, seconds(deadline - now)));
      }
      if (!was_gone) absence.since = now;
      if (absence.first_why.empty()) absence.first_why = gone;
      absence.why = gone;
    }
    char absent[48] = "";
    if (!absence.why.empty())
      std::snprintf(absent, sizeof absent, " (device gone %.0f s)", seconds(now - absence.since));
    if (!options.quiet && tty) {
      const int width = 30;
      const int filled = static_cast<int>(std::lround(coverage * width));
      std::fprintf(stderr, "\r[%-*s] %5.1f %% coverage, %llu samples%s ", width,
                   std::string(static_cast<std::size_t>(std::clamp(filled, 0, width)), '#').c_str(),
                   coverage * 100, static_cast<unsigned long long>(samples), absent);
    } else if (!options.quiet && now - last_line >= std::chrono::seconds(1)) {
      std::fprintf(stderr, "coverage %.3f samples %llu%s\n", coverage,
                   static_cast<unsigned long long>(samples), absent);
      last_line = now;
    }
    if (!ours) {
      end.why = session.is_object()
                    ? "another session (" + session.value("id", "?") + ") replaced it"
                    : "the daemon has no session";
      break;
    }
    if (!collecting) {
      const json reason = session.value("stop_reason", json());
      // duration is this run's own limit too: its --timeout's backstop, reached when a poll
      // came late.
      end.completed = reason == "coverage" || reason == "duration";
      if (!end.completed)
        end.why = "stop_reason " + (reason.is_string() ? reason.get<std::string>() : reason.dump());
      break;
    }
    if (g_interrupted || now >= deadline) {
      const auto [code, text] = daemon.request("POST", "/stop");
      if (g_interrupted) break;
      if (code == 409) continue;  // it stopped meanwhile: its stop_reason says by what
      if (code != 200) throw Failure{2, "POST /stop: HTTP " + std::to_string(code)};
      end.completed = true;
      end.timed_out = true;  // said once the fit says its coverage (say_timed_out)
      const json stopped = json::parse(text, nullptr, false);
      if (stopped.is_object()) end.session = stopped;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // poll period of the bar
  }
  if (!options.quiet && tty) std::fputc('\n', stderr);
  if (g_interrupted) throw Failure{2, "interrupted; the session was stopped"};
  const auto gone = absence.gone(std::chrono::steady_clock::now());
  if (!absence.first_why.empty())
    std::fprintf(stderr,
                 "magcal run: %s: the device was gone for %.1f s of this rotation (%s)%s; "
                 "the fit has only the samples that came\n",
                 what, seconds(gone), absence.first_why.c_str(),
                 absence.why.empty() ? "" : ", and still was at its end");
  if (!end.completed)
    std::fprintf(stderr,
                 "magcal run: %s: session %s was stopped by something other than this run (%s): "
                 "not completed, not fitted\n",
                 what, id.c_str(), end.why.c_str());
  return end;
}

// The reply of a rotation that was not completed: an error envelope (as a refusal's) with the
// session as it was last seen.
json not_completed(const RotationEnd& end) {
  return {{"error",
           {{"code", "ROTATION_NOT_COMPLETED"},
            {"message", "the session was stopped by something other than magcal run: " + end.why}}},
          {"session", end.session}};
}

struct Attempt {
  int exit_code = 0;  // 0 pass, 3 fail, 1 not completed, could not fit or verify, export refused
  json reply;         // the result, verification or refusal JSON
  std::string export_text;  // with --export: the export of the result
  std::string why_not;      // when it did not pass, for "--output not written (...)"
  // Set when no new rotation can change the outcome (a refusal of the setup, not the samples):
  // --until-pass ends here.
  std::optional<std::string> final_reason;
};

// The reason --until-pass ends at once when `reply`, a 422 of the daemon, refuses what no new
// rotation can change (report's refusal tables: a bad option, a prior or units of the setup, an
// export the target never takes); nullopt for a refusal of the samples or a code not known here.
std::optional<std::string> setup_refusal(const json& reply, const char* what) {
  const json* error = reply.is_object() && reply.contains("error") ? &reply["error"] : nullptr;
  const std::string code = error != nullptr && error->is_object() && error->contains("code") &&
                                   (*error)["code"].is_string()
                               ? (*error)["code"].get<std::string>()
                               : std::string();
  if (code.empty() || report::refusal_depends_on_samples(code)) return std::nullopt;
  return std::string("the ") + what + " refusal " + code +
         " does not depend on the samples: no rotation can change it";
}

// Names the failing checks of an acceptance object on stderr, with the reason a check gives;
// false.
bool report_failed_checks(const json& acceptance) {
  for (const json& check : acceptance.value("checks", json::array())) {
    if (check.value("pass", false)) continue;
    const std::string reason = check.value("reason", std::string());
    std::fprintf(stderr, "magcal run: acceptance failed: %s (value %s, limit %s)%s%s\n",
                 check.value("name", "?").c_str(), check["value"].dump().c_str(),
                 check["limit"].dump().c_str(), reason.empty() ? "" : ": ", reason.c_str());
  }
  return false;
}

// Names the failing checks on stderr; true when the reply passed. Without acceptance limits
// (none in magcald's config or --fit-body) a fit passes unless its own verdict is poor: a rig
// script that sets no limits must not pass a unit the fit itself calls poor.
bool report_acceptance(const json& reply, const json& fit) {
  if (!reply.contains("acceptance")) {
    // With no limits, the checks every verification is judged by (field_mismatch) still hold.
    const json judged = report::evaluate_acceptance(reply, report::AcceptanceLimits{});
    if (!judged.value("pass", false)) return report_failed_checks(judged);
    const json quality = fit.value("quality", json::object());
    if (quality.value("verdict", std::string()) != "poor") return true;
    std::string why;
    for (const json& issue : quality.value("issues", json::array()))
      why += (why.empty() ? "" : "; ") + issue.value("message", issue.value("code", "?"));
    std::fprintf(stderr, "magcal run: the fit's verdict is poor (no acceptance limits set): %s\n",
                 why.c_str());
    return false;
  }
  if (reply["acceptance"].value("pass", false)) return true;
  return report_failed_checks(reply["acceptance"]);
}

// The daemon's route to the export of `session`'s result: that session's, not the latest, as
// another client may fit meanwhile.
std::string export_route(const std::string& session, const RunOptions& options) {
  return "/sessions/" + session + "/result?format=" + *options.export_format +
         export_query(*report::parse_export_format(*options.export_format), options.export_options);
}

// The session whose fit a reply is or was verified with.
std::string fitted_session(const json& reply) {
  const json source = reply.value("calibration_source", json::object());
  return source.is_object() && source.contains("session_id")
             ? source.value("session_id", std::string("?"))
             : reply.value("session_id", std::string("?"));
}

// One unit, once: a rotation, the fit, its export, optionally a second rotation and its
// verification. The export is kept in memory: run() writes it only on a pass. Throws
// Failure{2} for an error (which no new attempt mends).
Attempt attempt_once(DaemonClient& daemon, const RunOptions& options) {
  const RotationEnd first = collect(daemon, options, "rotation 1");
  if (!first.completed)
    return {1, not_completed(first), {}, "the rotation was not completed", std::nullopt};
  int status = 0;
  const json fit = daemon.request_json("POST", "/fit", options.fit_body, &status);
  say_timed_out("rotation 1", options, first, status == 200 ? fit : json());
  if (status == 422) {
    std::fprintf(stderr, "magcal run: cannot calibrate: %s\n", error_text(fit).c_str());
    return {1, fit, {}, "the fit was refused", setup_refusal(fit, "fit")};
  }
  if (status != 200) throw Failure{2, "POST /fit: " + error_text(fit)};
  // POST /fit fits the daemon's current session: one another client started after this
  // rotation ended is not this unit's.
  const std::string rotation = first.session.value("id", "");
  if (fit.value("session_id", "") != rotation) {
    RotationEnd replaced = first;
    replaced.why = "another client's session " + fit.value("session_id", "?") +
                   " was the daemon's current one when this run fitted";
    std::fprintf(stderr, "magcal run: %s\n", replaced.why.c_str());
    return {1, not_completed(replaced), {}, "another client's session was fitted", std::nullopt};
  }
  Attempt attempt;
  attempt.reply = fit;
  if (options.export_format) {
    const std::string path = export_route(fit.value("session_id", ""), options);
    const auto [code, text] = daemon.request("GET", path);
    if (code == 422) {  // the target refuses this calibration: as `magcal fit --format`, exit 1
      const json refusal = json::parse(text, nullptr, false);
      const std::string why = refusal.is_discarded() ? text : error_text(refusal);
      std::fprintf(stderr, "magcal run: export refused (%s)\n", why.c_str());
      Attempt refused{1, fit, {}, "the export was refused", setup_refusal(refusal, "export")};
      return refused;
    }
    if (code != 200) {
      const json reply = json::parse(text, nullptr, false);
      throw Failure{2, "GET " + path + ": HTTP " + std::to_string(code) + " " +
                           (reply.is_discarded() ? text : error_text(reply))};
    }
    attempt.export_text = text;
  }
  if (options.verify) {
    // A limit a verification cannot be judged by (verdicts) is the fit's: judged on it, before
    // a second rotation that cannot change it.
    json fit_only = json::array();
    for (const json& check : fit.value("acceptance", json::object()).value("checks", json::array()))
      if (!report::limit_applies_to(check.value("name", ""),
                                    report::AcceptanceDocument::verification))
        fit_only.push_back(check);
    const bool fit_only_pass = std::all_of(fit_only.begin(), fit_only.end(),
                                           [](const json& c) { return c.value("pass", false); });
    if (!fit_only_pass) {
      report_failed_checks({{"checks", fit_only}});
      return {3, fit, {}, "the unit did not pass", std::nullopt};
    }
    const RotationEnd second = collect(daemon, options, "rotation 2 (verification)");
    if (!second.completed)
      return {1,
              not_completed(second),
              {},
              "the verification rotation was not completed",
              std::nullopt};
    // This rotation's calibration on the second rotation's samples: "latest" would take a fit
    // another client made meanwhile, even one of the second rotation itself.
    json body = {{"calibration", rotation}, {"session", second.session.value("id", "")}};
    if (options.fit_body.contains("acceptance")) {
      body["acceptance"] = options.fit_body["acceptance"];
      if (body["acceptance"].is_object())
        for (const std::string& name : report::acceptance_check_names())
          if (!report::limit_applies_to(name, report::AcceptanceDocument::verification))
            body["acceptance"].erase(name);
    }
    attempt.reply = daemon.request_json("POST", "/verify", body, &status);
    say_timed_out("rotation 2 (verification)", options, second,
                  status == 200 ? attempt.reply : json());
    if (status == 422) {
      std::fprintf(stderr, "magcal run: cannot verify: %s\n", error_text(attempt.reply).c_str());
      return {1,
              attempt.reply,
              {},
              "the verification was refused",
              setup_refusal(attempt.reply, "verification")};
    }
    if (status != 200) throw Failure{2, "POST /verify: " + error_text(attempt.reply)};
  }
  attempt.exit_code = report_acceptance(attempt.reply, fit) ? 0 : 3;
  if (attempt.exit_code != 0) attempt.why_not = "the unit did not pass";
  return attempt;
}

// Writes `text` to `path` whole or not at all: a temporary file beside it, renamed over it, so
// no reader sees half an export and a failed write leaves the earlier file as it was.
void write_whole(const std::string& path, const std::string& text) {
  const std::string temporary = path + ".tmp-" + std::to_string(getpid());
  const int fd = open(temporary.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0)
    throw Failure{2, "cannot write " + temporary + ": " + std::strerror(errno) + "; " + path +
                         " not written"};
  std::size_t done = 0;
  int error = 0;  // the errno of the step that failed
  while (done < text.size() && error == 0) {
    const ssize_t n = write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) error = errno;
    if (n == 0) error = EIO;  // a regular file that takes no byte
    if (n > 0) done += static_cast<std::size_t>(n);
  }
  if (error == 0 && fsync(fd) != 0) error = errno;
  close(fd);
  if (error == 0 && std::rename(temporary.c_str(), path.c_str()) != 0) error = errno;
  if (error != 0) {
    const std::string why = std::strerror(error);
    std::remove(temporary.c_str());
    throw Failure{2, "cannot write " + path + ": " + why + "; not written"};
  }
}

int run(int argc, char** argv) {
  const RunOptions options = parse_arguments(argc, argv);
  if (options.help) {
    std::fputs(
        (std::string(kRunUsageLine) + "\n\n" + kRunAbout + "\n" + report::setup_refusal_names() +
         ".\n\noptions:\n" + cli::options_help(run_options()))
            .c_str(),
        stdout);
    return 0;
  }
  struct sigaction action = {};
  action.sa_handler = on_interrupt;
  for (const int signal_number : kStopSignals) sigaction(signal_number, &action, nullptr);

  if (options.output) check_output_writable(*options.output);

  DaemonClient daemon(options.daemon, options.token);
  const int attempts = options.until_pass ? options.attempts.value_or(kDefaultAttempts) : 1;
  Attempt last;
  for (int n = 1; n <= attempts; ++n) {
    last = attempt_once(daemon, options);
    if (last.exit_code == 0) {
      if (options.until_pass && !last.reply.contains("acceptance"))
        std::fprintf(stderr,
                     "magcal run: warning: no acceptance limits (none in magcald's config or "
                     "--fit-body): --until-pass took the first fit not judged poor\n");
      break;
    }
    if (last.final_reason) {
      // Said even with --quiet: the run ends before the attempts it was given.
      if (options.until_pass)
        std::fprintf(stderr, "magcal run: attempt %d of %d: %s; not turning the unit again\n", n,
                     attempts, last.final_reason->c_str());
      break;
    }
    if (n < attempts && !options.quiet)
      std::fprintf(stderr, "magcal run: attempt %d of %d did not pass; turn the unit again\n", n,
                   attempts);
  }
  if (options.until_pass && !options.quiet && last.exit_code != 0 && !last.final_reason)
    std::fprintf(stderr, "magcal run: no pass in %d attempts\n", attempts);
  std::fputs((last.reply.dump(2) + "\n").c_str(), stdout);
  std::fflush(stdout);
  if (options.output) {
    if (last.exit_code == 0) {
      try {
        write_whole(*options.output, last.export_text);
      } catch (Failure& failure) {
        // The unit passed: its export stays in the daemon, where it can still be fetched.
        const std::string session = fitted_session(last.reply);
        failure.message += "; the unit passed (session " + session + "): its export is GET " +
                           export_route(session, options);
        throw;
      }
    } else {
      std::error_code error;
      std::fprintf(stderr, "magcal run: %s not written (%s)%s\n", options.output->c_str(),
                   last.why_not.c_str(),
                   std::filesystem::exists(*options.output, error)
                       ? "; the file there is an earlier one, left as it was"
                       : "");
    }
  }
  return last.exit_code;
}

}  // namespace

int run_run_command(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const Failure& failure) {
    std::fprintf(stderr, "magcal run: %s\n", failure.message.c_str());
    return failure.exit_code;
  } catch (const cli::UsageError& error) {
    cli::print_usage_error(stderr, "magcal run", kRunUsageLine, error.what());
    return 2;
  } catch (const std::exception& error) {
    std::fprintf(stderr, "magcal run: %s\n", error.what());
    return 2;
  }
}

}  // namespace magcal::programs
