// `magcal verify --daemon URL --calibration ID|latest [--session ID] [--token-file F]
// [--accept FILE|k=v,...]`, in magcal-client: magcald applies a stored calibration to a session
// it holds (POST /verify) and judges it by `magcal verify`'s default limits with its own limits
// over them, --accept's over those.
// Exit status as `magcal verify`: 0 verified (passed), 1 cannot verify, 2 usage or a request
// refused, 3 fails its limits, 4 the reply has "field_mismatch" (the calibrated field is not the
// calibration's: the session's samples are most likely in another unit than it) or fails a
// default limit.
#include <algorithm>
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
#include "verify_options.hpp"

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

constexpr char kFilesOnly[] = "files only (magcal verify FILE): not with --daemon";

constexpr const char* kUsageLine =
    "usage: magcal verify --daemon URL --calibration ID|latest [--session ID] [options]";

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
        "acceptance limits overriding magcald's, as `magcal fit --accept` (verdicts is for fits "
        "only)"},
       [](O& o, V v) { o.accept = verification_accept_argument(v); }},
      {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
  };
  return table;
}

// The options of `magcal verify` FILE that say how to read it, taken from its table: with
// --daemon, magcald reads its own samples, so they are named as misplaced rather than unknown.
const std::vector<cli::OptionText>& file_only_options() {
  static const std::vector<cli::OptionText> rows = [] {
    std::vector<cli::OptionText> out;
    for (const VerifyOption& row : verify_options())
      if (row.reads_file) out.push_back({row.name, row.value_name, "", kFilesOnly});
    return out;
  }();
  return rows;
}

// The rows the parser and --help take: --daemon's own with the files-only ones before --help.
std::vector<const cli::OptionText*> option_rows() {
  std::vector<const cli::OptionText*> rows = cli::rows_of(daemon_verify_options());
  const auto help = std::find_if(rows.begin(), rows.end(),
                                 [](const cli::OptionText* row) { return row->name == "help"; });
  std::vector<const cli::OptionText*> files_only;
  for (const cli::OptionText& row : file_only_options()) files_only.push_back(&row);
  rows.insert(help, files_only.begin(), files_only.end());
  return rows;
}

bool is_file_only(const cli::OptionText* row) {
  const std::vector<cli::OptionText>& rows = file_only_options();
  return std::any_of(rows.begin(), rows.end(), [&](const cli::OptionText& r) { return &r == row; });
}

DaemonVerifyOptions parse_arguments(int argc, char** argv) {
  DaemonVerifyOptions options;
  const std::vector<const cli::OptionText*> rows = option_rows();
  const cli::Tokens tokens =
      cli::tokenize(std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc), rows);
  for (const cli::Given& given : tokens.given) {
    const cli::OptionText* row = rows[given.row];
    if (is_file_only(row))
      throw cli::UsageError("--" + std::string(row->name) +
                            " applies to files only, not with --daemon");
    // Any other row is one of daemon_verify_options().
    cli::apply(*static_cast<const cli::Option<DaemonVerifyOptions>*>(row), given.value, options);
  }
  const std::vector<std::string>& operands = tokens.operands;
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
    const std::string text =
        std::string(kUsageLine) +
        "\n\n"
        "magcald applies the fit of session ID (or its newest) to the samples of --session\n"
        "and judges them by the default limits " +
        default_verification_limits_text() +
        "\nwith its limits over them, --accept's over those (a limit given overrides its\n"
        "default; the other default stays).\n"
        "Exit status as `magcal verify`, 4 included: the reply has \"field_mismatch\"\n"
        "(the samples most likely in another unit) or fails a default limit.\n\n"
        "options:\n" +
        cli::options_help(option_rows());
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
  if (report::fails_default_limit(reply["acceptance"])) {
    std::fprintf(stderr, "magcal verify: session %s: not verified: %s\n",
                 reply.value("session_id", "?").c_str(), default_limits_failed_text().c_str());
    return 4;
  }
  return 3;
}

}  // namespace

int run_verify_daemon_command(int argc, char** argv) {
  // The daemon's refusals (DaemonError) are its answers, not internal errors.
  return run_reporting_errors("magcal verify", kUsageLine, "", [&] { return run(argc, argv); });
}

}  // namespace magcal::programs
