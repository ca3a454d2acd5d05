#include "options.hpp"

#include "magcal/cli/option_table.hpp"
#include "magcal/cli/text.hpp"
#include "magcal/enum_names.hpp"
#include "magcal/input/small_file.hpp"
#include "result_hook.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

namespace magcal::daemon {

namespace {

long parse_integer(const std::string& text, long low, long high, const char* expected) {
  long value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc() || end != text.data() + text.size() || value < low || value > high)
    throw std::invalid_argument(expected);
  return value;
}

std::chrono::milliseconds parse_seconds(const std::string& text) {
  double seconds = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), seconds);
  if (error != std::errc() || end != text.data() + text.size() || !std::isfinite(seconds) ||
      seconds < 0.01 || seconds > 3600)
    throw std::invalid_argument("expected seconds between 0.01 and 3600, e.g. 2 or 0.5");
  return std::chrono::milliseconds(std::lround(seconds * 1000));
}

// --log-level's names (enum_names.hpp).
constexpr EnumName<LogLevel> kLogLevelNames[] = {{LogLevel::error, "error"},
                                                 {LogLevel::warning, "warning"},
                                                 {LogLevel::notice, "notice"},
                                                 {LogLevel::info, "info"},
                                                 {LogLevel::debug, "debug"}};

// Speeds termios can set (serial_port.cpp maps each to its B constant).
constexpr int kBaudRates[] = {1200,   2400,   4800,   9600,   19200,  38400,  57600,
                              115200, 230400, 460800, 500000, 576000, 921600, 1000000};

// "expected a standard baud rate: 1200, 2400, ...": every rate of the table, so the message
// cannot leave out one the parser takes.
std::string baud_rates_expected() {
  std::string text = "expected a standard baud rate:";
  for (const int rate : kBaudRates)
    text += (rate == kBaudRates[0] ? " " : ", ") + std::to_string(rate);
  return text;
}

// The value of --units and --input-units: a unit of the table but unknown.
protocol::Units unit_value(const std::string& v) {
  const auto units = protocol::parse_units(v);
  if (!units || *units == protocol::Units::unknown)
    throw std::invalid_argument("expected one of " + unit_names());
  return *units;
}

template <auto Member>
bool same_as(const Options& a, const Options& b) {
  return a.*Member == b.*Member;
}

bool same_listen(const Options& a, const Options& b) {
  return a.listen_host == b.listen_host && a.listen_port == b.listen_port;
}

// A row of magcald's table: the option, what a reload does when its value changed, and how two
// configurations are compared on it (nullptr: never, as for the command line's own rows).
struct DaemonOption : cli::Option<Options> {
  OnReload on_reload = OnReload::never;
  bool (*same)(const Options&, const Options&) = nullptr;
};

// Every option of magcald, on the command line (--name) and in the config file (name = value):
// the parser, the config file, --help and the reload all come from this table. The rows
// without a value and "config" are the command line's only.
const std::vector<DaemonOption>& option_table() {
  // Help is a view: the text built from the names lives as long as the table.
  static const std::string log_level_help = "one of " + spellings(kLogLevelNames);
  static const std::vector<DaemonOption> table = {
      {{{"device", "PATH|sim[:k=v,...]", "sim",
         "tty of the bridge (/dev/ttyUSB0, /dev/serial/by-id/..., /dev/magcal-bridge), or the "
         "built-in simulated bridge (keys: magcal-sim's options, which `magcal-sim --help` lists)"},
        [](Options& o, const std::string& v) {
          if (v.empty())
            throw std::invalid_argument("expected a tty path, sim or sim:key=value,...");
          o.device = v;
        }},
       OnReload::restart,
       same_as<&Options::device>},
      {{{"baud", "N", "115200", "serial speed, bits/s"},
        [](Options& o, const std::string& v) {
          const long baud = parse_integer(v, 1, 10'000'000, baud_rates_expected().c_str());
          if (std::find(std::begin(kBaudRates), std::end(kBaudRates), baud) == std::end(kBaudRates))
            throw std::invalid_argument(baud_rates_expected());
          o.baud = static_cast<int>(baud);
        }},
       OnReload::restart,
       same_as<&Options::baud>},
      {{{"format", "F", "auto",
         cli::lasting_text("what the bridge sends: one of " + protocol::format_names())},
        [](Options& o, const std::string& v) {
          if (v == "auto" || v == "automatic") {
            o.format = protocol::Format::automatic;
            return;
          }
          const auto format = protocol::parse_format(v);
          if (!format) throw std::invalid_argument("expected one of " + protocol::format_names());
          o.format = *format;
        }},
       OnReload::restart,
       same_as<&Options::format>},
      {{{"chip", "C", "hmc5883l",
         cli::lasting_text("the magnetometer: one of " + protocol::chip_names())},
        [](Options& o, const std::string& v) {
          const auto chip = protocol::parse_chip(v);
          if (!chip) throw std::invalid_argument("expected one of " + protocol::chip_names());
          o.chip = *chip;
          o.chip_source = ChipSource::configured;
        }},
       OnReload::restart,
       same_as<&Options::chip>},
      {{{"units", "U", "uT",
         cli::lasting_text("unit samples are stored and fitted in: one of " + unit_names() +
                           " (binary frames are converted by their own gain, in counts a gain "
                           "change stops the session; MotionCal lines are 0.1 uT, never counts)")},
        [](Options& o, const std::string& v) { o.units = unit_value(v); }},
       OnReload::restart,
       same_as<&Options::units>},
      {{{"input-units", "U", "counts",
         cli::lasting_text("what ascii lines carry: one of " + unit_names())},
        [](Options& o, const std::string& v) { o.input_units = unit_value(v); }},
       OnReload::restart,
       same_as<&Options::input_units>},
      {{{"listen", "HOST:PORT", "127.0.0.1:8750",
         cli::lasting_text(std::string("HTTP address; beyond loopback give a token with ") +
                           kTokenWays)},
        [](Options& o, const std::string& v) {
          const auto colon = v.rfind(':');
          if (colon == std::string::npos || colon == 0)
            throw std::invalid_argument("expected HOST:PORT, e.g. 127.0.0.1:8750");
          std::string host = v.substr(0, colon);
          if (host.size() > 2 && host.front() == '[' && host.back() == ']')
            host = host.substr(1, host.size() - 2);  // [::1]:8750
          o.listen_port = static_cast<int>(
              parse_integer(v.substr(colon + 1), 0, 65535, "expected HOST:PORT, port 0..65535"));
          o.listen_host = host;
        }},
       OnReload::restart,
       same_listen},
      {{{"state-dir", "DIR", "/var/lib/magcal", "sessions, samples and results"},
        [](Options& o, const std::string& v) {
          if (v.empty()) throw std::invalid_argument("expected a directory path");
          o.state_dir = v;
        }},
       OnReload::restart,
       same_as<&Options::state_dir>},
      {{{"token-file", "FILE", "", "bearer token for the HTTP API (first line of FILE)"},
        [](Options& o, const std::string& v) {
          if (v.empty()) throw std::invalid_argument("expected a file path");
          o.token_file = v;
        }},
       OnReload::applied,
       same_as<&Options::token_file>},
      {{{"token-credential", "NAME", "",
         "bearer token from the systemd credential NAME (LoadCredential=; instead of "
         "--token-file)"},
        [](Options& o, const std::string& v) {
          if (v.empty()) throw std::invalid_argument("expected a credential name");
          o.token_credential = v;
        }},
       OnReload::applied,
       same_as<&Options::token_credential>},
      {{{"log-level", "L", "info", log_level_help},
        [](Options& o, const std::string& v) {
          const auto level = parse_name(kLogLevelNames, v);
          if (!level) throw std::invalid_argument("expected one of " + spellings(kLogLevelNames));
          o.log_level = *level;
        }},
       OnReload::applied,
       same_as<&Options::log_level>},
      {{{"reconnect-max", "SECONDS", "2", "cap of the reopen backoff after an unplug"},
        [](Options& o, const std::string& v) { o.reconnect_max = parse_seconds(v); }},
       OnReload::restart,
       same_as<&Options::reconnect_max>},
      {{{"stale-after", "SECONDS", "2", "no frame for this long marks the device stale"},
        [](Options& o, const std::string& v) { o.stale_after = parse_seconds(v); }},
       OnReload::restart,
       same_as<&Options::stale_after>},
      {{{"download-stall-timeout", "SECONDS", "120",
         "reset a download whose client takes no byte for this long"},
        [](Options& o, const std::string& v) { o.download_stall_timeout = parse_seconds(v); }},
       OnReload::restart,
       same_as<&Options::download_stall_timeout>},
      {{{"on-result", "\"PROGRAM ARGS\"", "",
         "run PROGRAM ARGS FILE after every fit and verification (no shell; absolute path)"},
        [](Options& o, const std::string& v) { o.on_result = parse_hook_command(v); }},
       OnReload::applied,
       same_as<&Options::on_result>},
      {{{"on-result-timeout", "SECONDS", "10", "kill the hook after this long"},
        [](Options& o, const std::string& v) { o.on_result_timeout = parse_seconds(v); }},
       OnReload::applied,
       same_as<&Options::on_result_timeout>},
      {{{"config", "FILE", "",
         "key = value lines with the names above (flags override the file); an [acceptance] "
         "section holds the pass/fail limits of /fit and /verify"},
        [](Options& o, const std::string& v) {
          if (v.empty()) throw std::invalid_argument("is not a file path");
          o.config_file = v;
        }},
       OnReload::never,
       nullptr},
      {{{"help", "", "", "this text"}, [](Options& o, const std::string&) { o.show_help = true; }},
       OnReload::never,
       nullptr},
      {{{"version", "", "", "the version"},
        [](Options& o, const std::string&) { o.show_version = true; }},
       OnReload::never,
       nullptr},
  };
  return table;
}

std::vector<const cli::OptionText*> option_rows() {
  std::vector<const cli::OptionText*> rows;
  for (const auto& option : option_table()) rows.push_back(&option);
  return rows;
}

// The row of a config file key or a flag, or nullptr.
const DaemonOption* find_option(const std::string& key) {
  for (const auto& option : option_table())
    if (option.name == key) return &option;
  return nullptr;
}

using cli::trim;

void apply(Options& options, const std::string& key, const std::string& value,
           const std::string& where) {
  const auto* option = find_option(key);
  if (option == nullptr || option->value_name.empty())
    throw OptionsError(where + "unknown key '" + key + "'");
  try {
    option->set(options, value);
  } catch (const std::invalid_argument& error) {
    throw OptionsError(where + "bad value '" + value + "' for '" + key + "': " + error.what());
  }
}

// A config line's `key = value` without its comment. '#' starts a comment, except inside a
// value written in quotes (`device = "/dev/by-id/x#1"`): only a quote that opens the value
// opens one, so an apostrophe inside a plain value (`state-dir = /srv/bob's  # dir`) is text.
std::string without_comment(const std::string& line) {
  std::size_t from = 0;
  const auto equals = line.find('=');
  if (equals != std::string::npos) {
    const auto value = line.find_first_not_of(" \t", equals + 1);
    if (value != std::string::npos && (line[value] == '"' || line[value] == '\'')) {
      const auto closing = line.find(line[value], value + 1);
      from = closing == std::string::npos ? line.size() : closing + 1;
    }
  }
  const auto hash = line.find('#', from);
  return hash == std::string::npos ? line : line.substr(0, hash);
}

// A value as written, or the text between the quotes around it: people quote values as other
// config files take them (`device = "/dev/serial/by-id/usb-FTDI x"`), and a quote kept would
// name a device or unit that does not exist.
std::string unquoted(const std::string& value, const std::string& where) {
  if (value.empty() || (value.front() != '"' && value.front() != '\'')) return value;
  if (value.size() < 2 || value.back() != value.front())
    throw OptionsError(where + "value " + value + " has no closing " + value.front() +
                       " at its end");
  return value.substr(1, value.size() - 2);
}

// apply_config_file's work, whose errors it passes on as ConfigFileError.
void apply_config_lines(const std::string& path, Options& options) {
  // Read whole and bounded first: a FIFO, a device or a directory named by --config must stop
  // start-up (or a reload) with a reason, never block it or read as an empty file.
  std::string text;
  try {
    // Editors on Windows start a UTF-8 file with a byte order mark; it is not part of a key.
    text = input::read_small_text_file(path, input::kMaxConfigFileBytes).text;
  } catch (const input::SmallFileError& error) {
    throw OptionsError(std::string("config file: ") + error.what());
  }
  std::istringstream in(text);
  std::string line;
  bool in_acceptance = false;  // after an [acceptance] line
  // Where each key was set ("[acceptance]" keys apart): a second setting is refused, since
  // which one was meant cannot be known.
  std::map<std::string, int> set_on_line;
  for (int number = 1; std::getline(in, line); ++number) {
    const std::string where = path + ":" + std::to_string(number) + ": ";
    const std::string content = trim(without_comment(line));
    if (content.empty()) continue;
    if (content.front() == '[') {
      if (content != "[acceptance]")
        throw OptionsError(where + "unknown section '" + content + "' (known: [acceptance])");
      in_acceptance = true;
      continue;
    }
    const auto equals = content.find('=');
    if (equals == std::string::npos)
      throw OptionsError(where + "expected 'key = value', got '" + content + "'");
    const std::string key = trim(content.substr(0, equals));
    const std::string value = unquoted(trim(content.substr(equals + 1)), where);
    if (key == "config") throw OptionsError(where + "'config' cannot be set in a config file");
    const std::string qualified = in_acceptance ? "[acceptance] " + key : key;
    if (const auto [first, fresh] = set_on_line.emplace(qualified, number); !fresh)
      throw OptionsError(where + "key '" + qualified + "' is set twice, on lines " +
                         std::to_string(first->second) + " and " + std::to_string(number));
    if (in_acceptance) {
      try {
        report::set_acceptance_limit(options.acceptance, key, value);
      } catch (const report::AcceptanceError& error) {
        throw OptionsError(where + error.what());
      }
      continue;
    }
    apply(options, key, value, where);
    if (key == "listen") options.listen_given_by = path + ":" + std::to_string(number) + ": listen";
  }
  try {
    report::check_acceptance_limits(options.acceptance);
  } catch (const report::AcceptanceError& error) {
    throw OptionsError(path + ": " + error.what());
  }
}

}  // namespace

void apply_config_file(const std::string& path, Options& options) {
  try {
    apply_config_lines(path, options);
  } catch (const OptionsError& error) {
    throw ConfigFileError(error.what());
  }
}

Options parse_options(const std::vector<std::string>& args) {
  // Every flag is checked first and the --config file applied before any of them, so flags
  // override the file wherever they stand.
  cli::Tokens tokens;
  try {
    tokens = cli::tokenize(args, option_rows());
  } catch (const cli::UsageError& error) {
    throw OptionsError(error.what());
  }
  if (!tokens.operands.empty())
    throw OptionsError("unexpected argument '" + tokens.operands.front() + "'");
  Options options;
  std::vector<const cli::Given*> flags;
  for (const cli::Given& given : tokens.given) {
    const auto& option = option_table()[given.row];
    if (option.value_name.empty() || option.name == "config") try {
        cli::apply(option, given.value, options);
      } catch (const cli::UsageError& error) {
        throw OptionsError(error.what());
      }
    else
      flags.push_back(&given);
  }
  if (options.show_help || options.show_version) return options;
  if (options.config_file) apply_config_file(*options.config_file, options);
  for (const cli::Given* given : flags) {
    const std::string key(option_table()[given->row].name);
    apply(options, key, given->value, "option --" + key + ": ");
    if (key == "listen") options.listen_given_by = "--listen";
  }
  if (options.token_file && options.token_credential)
    throw OptionsError("token-file and token-credential name two tokens: set one of them");
  return options;
}

ConfigChanges config_changes(const Options& running, const Options& fresh) {
  ConfigChanges changes;
  for (const auto& option : option_table()) {
    if (option.same == nullptr || option.same(running, fresh)) continue;
    (option.on_reload == OnReload::applied ? changes.applied : changes.restart)
        .emplace_back(option.name);
  }
  if (report::acceptance_limits_json(running.acceptance) !=
      report::acceptance_limits_json(fresh.acceptance))
    changes.applied.emplace_back("[acceptance]");
  return changes;
}

std::optional<OnReload> on_reload_of(const std::string& key) {
  const auto* option = find_option(key);
  if (option == nullptr) return std::nullopt;
  return option->on_reload;
}

std::optional<std::string> default_of(const std::string& key) {
  const auto* option = find_option(key);
  if (option == nullptr) return std::nullopt;
  return std::string(option->default_text);
}

std::vector<std::string> config_keys() {
  std::vector<std::string> keys;
  for (const auto& option : option_table())
    if (option.on_reload != OnReload::never) keys.emplace_back(option.name);
  return keys;
}

const char* usage_line() {
  return "usage: magcald [options]";
}

std::string usage_text() {
  return std::string(usage_line()) +
         "\n\n"
         "Reads a 3-axis magnetometer through a USB-serial bridge, keeps calibration sessions and\n"
         "serves them over HTTP. Documentation: " MAGCAL_DOC_DIR
         "/magcald.md\n"
         "(daemon/README.md in the source).\n"
         "\n"
         "options:\n" +
         cli::options_help(option_rows());
}

const char* to_string(LogLevel level) {
  return name_of(kLogLevelNames, level, "info");
}

}  // namespace magcal::daemon
