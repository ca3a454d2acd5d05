// `magcal verify --daemon URL --calibration ID|latest [--session ID] [--token-file F]
// [--accept FILE|k=v,...]`, in magcal-client: magcald applies a stored calibration to a session
// it holds (POST /verify) and judges it by its limits, overridden by --accept's.
// Exit status as `magcal verify`: 0 verified (passed), 1 cannot verify, 2 usage or a request
// refused, 3 fails its limits, 4 the reply has "field_mismatch" (the calibrated field is not the
// calibration's: the session's samples are most likely in another unit than it).
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include "accept_option.hpp"
#include "commands.hpp"
#include "daemon_client.hpp"
#include "input_error.hpp"
#include "magcal/cli/daemon_rows.hpp"
#include "magcal/cli/option_table.hpp"
#include "magcal/report/acceptance.hpp"

namespace magcal::programs {
namespace {

struct DaemonVerifyOptions {
  std::string daemon;  // URL
  std::string calibration;
  std::optional<std::string> session;
  std::optional<std::string> token;
  std::optional<report::AcceptanceLimits> accept;
  bool help = false;
};

constexpr const char* kUsageLine =
    "usage: magcal verify --daemon URL --calibration ID|latest [--session ID] [options]";

// An option of `magcal verify` FILE that says how to read the file: with --daemon, magcald
// reads its own samples, so it is named as misplaced rather than unknown.
template <const char* name>
void files_only(DaemonVerifyOptions&, const std::string&) {
  throw cli::UsageError(std::string("--") + name + " applies to files only, not with --daemon");
}
constexpr char kUnits[] = "units";
constexpr char kInputUnits[] = "input-units";
constexpr char kColumns[] = "columns";
constexpr char kSkipBad[] = "skip-bad";

// Every option of `magcal verify --daemon`: the parser and --help both come from this table.
const std::vector<cli::Option<DaemonVerifyOptions>>& daemon_verify_options() {
  using O = DaemonVerifyOptions;
  using V = const std::string&;
  static const std::vector<cli::Option<O>> table = {
      cli::daemon_url_row<O>(),
      {{"calibration", "ID|latest", "",
        "the session whose fit is applied, or latest for the newest fit (required)"},
       [](O& o, V v) {
         if (v.empty()) throw std::invalid_argument("is not a session id");
         o.calibration = v;
       }},
      {{"session", "ID", "the current session", "the session whose samples are verified"},
       [](O& o, V v) { o.session = v; }},
      cli::token_file_row<O, token_argument>(),
      {{"accept", "FILE|k=v,...", "magcald's configured limits",
        "acceptance limits overriding magcald's, as `magcal fit --accept`"},
       [](O& o, V v) { o.accept = accept_argument(v); }},
      {{kUnits, "U", "", "files only (magcal verify FILE): not with --daemon"}, files_only<kUnits>},
      {{kInputUnits, "U", "", "files only: not with --daemon"}, files_only<kInputUnits>},
      {{kColumns, "a,b,c", "", "files only: not with --daemon"}, files_only<kColumns>},
      {{kSkipBad, "", "", "files only: not with --daemon"}, files_only<kSkipBad>},
      {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
  };
  return table;
}

DaemonVerifyOptions parse_arguments(int argc, char** argv) {
  DaemonVerifyOptions options;
  const std::vector<std::string> operands =
      cli::parse(daemon_verify_options(), argc, argv, options);
  if (options.help) return options;
  if (!operands.empty())
    throw cli::UsageError("--daemon verifies a session of magcald, not a FILE ('" + operands[0] +
                          "')");
  if (options.daemon.empty()) throw cli::UsageError("--daemon URL is required");
  if (options.calibration.empty())
    throw cli::UsageError("--calibration ID|latest is required (the session whose fit is applied)");
  return options;
}

int run(int argc, char** argv) {
  const DaemonVerifyOptions options = parse_arguments(argc, argv);
  if (options.help) {
    const std::string text = std::string(kUsageLine) +
                             "\n\n"
                             "magcald applies the fit of session ID (or its newest) to the "
                             "samples of --session\n"
                             "and judges them by its limits, overridden by --accept's. Exit "
                             "status as `magcal verify`,\n"
                             "4 included: the reply has \"field_mismatch\" (the samples most "
                             "likely in another unit).\n\n"
                             "options:\n" +
                             cli::options_help(daemon_verify_options());
    std::fputs(text.c_str(), stdout);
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
  if (status != 200) throw InputError("POST /verify: " + error_text(reply));
  std::fputs((reply.dump(2) + "\n").c_str(), stdout);
  if (reply.contains("field_mismatch")) {
    std::fprintf(stderr,
                 "magcal verify: session %s: %s; check the \"units\" of the calibration's result "
                 "and of the session\n",
                 reply.value("session_id", "?").c_str(),
                 reply["field_mismatch"].value("message", "?").c_str());
    return 4;
  }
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
  // The daemon's refusals (DaemonError) are its answers, not internal errors.
  return run_reporting_errors("magcal verify", kUsageLine, "", [&] { return run(argc, argv); });
}

}  // namespace magcal::programs
