// magcald's configuration: command-line flags and the config file share one set of names
// (`--device X` on the command line is `device = X` in the file); flags override the file.
#pragma once

#include <chrono>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "magcal/chip_source.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/report/acceptance.hpp"

namespace magcal::daemon {

enum class LogLevel { error = 3, warning = 4, notice = 5, info = 6, debug = 7 };  // syslog numbers

// Every way magcald takes a bearer token (each also a config key, without the dashes): named by
// --listen's help and by the refusal of a listener beyond loopback without a token.
inline constexpr const char* kTokenWays =
    "--token-file FILE or --token-credential NAME (a systemd credential, LoadCredential=)";

struct Options {
  std::string device = "sim";  // tty path, "sim" or "sim:key=value,..."
  int baud = 115200;           // serial speed, bits/s
  protocol::Format format = protocol::Format::automatic;
  protocol::Chip chip = protocol::Chip::hmc5883l;
  // configured once --chip or the file's `chip =` names it: the operator's word, not a guess.
  ChipSource chip_source = ChipSource::fallback;
  // Samples are stored and fitted in this unit (binary frames converted by their own gain).
  protocol::Units units = protocol::Units::microtesla;
  // What an ascii line's numbers are in (a text line carries no gain): kept as declared.
  protocol::Units input_units = protocol::Units::counts;
  std::string listen_host = "127.0.0.1";
  int listen_port = 8750;  // 0 = any free port (tests read it from the log)
  // Where the listen address was given, for its refusal: "--listen" or "FILE:LINE: listen".
  std::string listen_given_by = "--listen";
  std::string state_dir = "/var/lib/magcal";
  // The bearer token: a file, or a systemd credential's name ($CREDENTIALS_DIRECTORY/NAME, for a
  // unit whose user cannot own a file: DynamicUser=). At most one of the two.
  std::optional<std::string> token_file;
  std::optional<std::string> token_credential;
  LogLevel log_level = LogLevel::info;
  std::chrono::milliseconds reconnect_max{2000};  // cap of the reopen backoff
  std::chrono::milliseconds stale_after{2000};    // no frame for this long -> device stale
  // A download whose client takes no byte for this long is reset (web::ServerOptions').
  std::chrono::milliseconds download_stall_timeout{120'000};
  std::optional<std::string> config_file;
  // The config file's [acceptance] section: limits every /fit and /verify is judged by (a
  // request's "acceptance" overrides them key by key).
  report::AcceptanceLimits acceptance;
  // Program (and arguments) run with each stored result file's path; empty = none.
  std::vector<std::string> on_result;
  std::chrono::milliseconds on_result_timeout{10000};  // the hook is killed after this
  bool show_help = false;
  bool show_version = false;
};

// What a SIGHUP reload does with a key whose value changed (a column of magcald's option table).
enum class OnReload {
  applied,  // takes effect at once
  restart,  // named in the reload's warning; the running value stays until a restart
  never,    // no config file value (config, help, version)
};

// The keys whose values differ between the running configuration and a re-read one, in table
// order, by what a reload does with them; "[acceptance]" (applied) when any limit differs.
struct ConfigChanges {
  std::vector<std::string> applied;
  std::vector<std::string> restart;
};
ConfigChanges config_changes(const Options& running, const Options& fresh);

// The option table's OnReload of a key; nullopt for no such key.
std::optional<OnReload> on_reload_of(const std::string& key);

// The option table's default of a key as --help shows it ("" when it has none); nullopt for no
// such key.
std::optional<std::string> default_of(const std::string& key);

// The config file's keys (the table's rows a reload reads), in table order.
std::vector<std::string> config_keys();

// A bad flag, key or value; the message names the flag or the file and line.
class OptionsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A config file that cannot be read or holds a bad line: its FILE:LINE message says it all. The
// command line was right, so no usage line follows it (under Restart=on-failure each try logs it).
class ConfigFileError : public OptionsError {
 public:
  using OptionsError::OptionsError;
};

// Parses argv (and the --config file it names, applied first). Throws OptionsError (a
// ConfigFileError for the file).
Options parse_options(const std::vector<std::string>& args);

// Applies the config file's `key = value` lines ('#' starts a comment) to `options`; after an
// `[acceptance]` line the keys are acceptance limits (report/acceptance.hpp).
// Throws ConfigFileError naming "file:line" for an unknown key or a bad value.
void apply_config_file(const std::string& path, Options& options);

// "usage: magcald [options]", and the whole --help text, both from the option table.
const char* usage_line();
std::string usage_text();

const char* to_string(LogLevel level);

}  // namespace magcal::daemon
