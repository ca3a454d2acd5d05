#include "options.hpp"

#include "result_hook.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>

namespace magcal::daemon {

namespace {

// A setter parses one value into Options; it throws std::invalid_argument saying what it expected.
using Setter = std::function<void(Options&, const std::string&)>;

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

// Speeds termios can set (serial_port.cpp maps each to its B constant).
constexpr int kBaudRates[] = {1200,   2400,   4800,   9600,   19200,  38400,  57600,
                              115200, 230400, 460800, 500000, 576000, 921600, 1000000};

const std::map<std::string, Setter>& setters() {
  static const std::map<std::string, Setter> table = {
      {"device",
       [](Options& o, const std::string& v) {
         if (v.empty())
           throw std::invalid_argument("expected a tty path, sim or sim:key=value,...");
         o.device = v;
       }},
      {"baud",
       [](Options& o, const std::string& v) {
         const long baud = parse_integer(v, 1, 10'000'000, "expected a standard baud rate");
         if (std::find(std::begin(kBaudRates), std::end(kBaudRates), baud) == std::end(kBaudRates))
           throw std::invalid_argument(
               "expected a standard baud rate (1200 ... 115200, 230400, 460800, 921600, 1000000)");
         o.baud = static_cast<int>(baud);
       }},
      {"format",
       [](Options& o, const std::string& v) {
         if (v == "auto" || v == "automatic") {
           o.format = protocol::Format::automatic;
           return;
         }
         const auto format = protocol::parse_format(v);
         if (!format) throw std::invalid_argument("expected auto, binary, ascii or motioncal");
         o.format = *format;
       }},
      {"chip",
       [](Options& o, const std::string& v) {
         const auto chip = protocol::parse_chip(v);
         if (!chip) throw std::invalid_argument("expected hmc5883l or qmc5883l");
         o.chip = *chip;
       }},
      {"units",
       [](Options& o, const std::string& v) {
         const auto units = protocol::parse_units(v);
         if (!units || *units == protocol::Units::unknown)
           throw std::invalid_argument("expected ut, gauss, mg or counts");
         o.units = *units;
       }},
      {"input-units",
       [](Options& o, const std::string& v) {
         const auto units = protocol::parse_units(v);
         if (!units || *units == protocol::Units::unknown)
           throw std::invalid_argument("expected counts, ut, gauss or mg");
         o.input_units = *units;
       }},
      {"listen",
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
      {"state-dir",
       [](Options& o, const std::string& v) {
         if (v.empty()) throw std::invalid_argument("expected a directory path");
         o.state_dir = v;
       }},
      {"token-file",
       [](Options& o, const std::string& v) {
         if (v.empty()) throw std::invalid_argument("expected a file path");
         o.token_file = v;
       }},
      {"log-level",
       [](Options& o, const std::string& v) {
         static const std::map<std::string, LogLevel> levels = {{"error", LogLevel::error},
                                                                {"warning", LogLevel::warning},
                                                                {"notice", LogLevel::notice},
                                                                {"info", LogLevel::info},
                                                                {"debug", LogLevel::debug}};
         const auto it = levels.find(v);
         if (it == levels.end())
           throw std::invalid_argument("expected error, warning, notice, info or debug");
         o.log_level = it->second;
       }},
      {"reconnect-max",
       [](Options& o, const std::string& v) { o.reconnect_max = parse_seconds(v); }},
      {"stale-after", [](Options& o, const std::string& v) { o.stale_after = parse_seconds(v); }},
      {"on-result", [](Options& o, const std::string& v) { o.on_result = parse_hook_command(v); }},
      {"on-result-timeout",
       [](Options& o, const std::string& v) { o.on_result_timeout = parse_seconds(v); }},
  };
  return table;
}

std::string trim(const std::string& text) {
  const auto first = text.find_first_not_of(" \t\r");
  if (first == std::string::npos) return {};
  const auto last = text.find_last_not_of(" \t\r");
  return text.substr(first, last - first + 1);
}

void apply(Options& options, const std::string& key, const std::string& value,
           const std::string& where) {
  const auto it = setters().find(key);
  if (it == setters().end()) throw OptionsError(where + "unknown key '" + key + "'");
  try {
    it->second(options, value);
  } catch (const std::invalid_argument& error) {
    throw OptionsError(where + "bad value '" + value + "' for '" + key + "': " + error.what());
  }
}

}  // namespace

void apply_config_file(const std::string& path, Options& options) {
  std::ifstream in(path);
  if (!in) throw OptionsError("cannot read config file '" + path + "'");
  std::string line;
  bool in_acceptance = false;  // after an [acceptance] line
  for (int number = 1; std::getline(in, line); ++number) {
    const std::string where = path + ":" + std::to_string(number) + ": ";
    const auto hash = line.find('#');
    const std::string content = trim(hash == std::string::npos ? line : line.substr(0, hash));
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
    const std::string value = trim(content.substr(equals + 1));
    if (key == "config") throw OptionsError(where + "'config' cannot be set in a config file");
    if (in_acceptance) {
      try {
        report::set_acceptance_limit(options.acceptance, key, value);
      } catch (const report::AcceptanceError& error) {
        throw OptionsError(where + error.what());
      }
      continue;
    }
    apply(options, key, value, where);
  }
}

Options parse_options(const std::vector<std::string>& args) {
  // Two passes: find --config first, so the file is applied before every flag.
  std::vector<std::pair<std::string, std::string>> flags;
  Options options;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg == "--help" || arg == "-h") {
      options.show_help = true;
      continue;
    }
    if (arg == "--version") {
      options.show_version = true;
      continue;
    }
    if (arg.rfind("--", 0) != 0) throw OptionsError("unexpected argument '" + arg + "'");
    std::string key = arg.substr(2), value;
    const auto equals = key.find('=');
    if (equals != std::string::npos) {
      value = key.substr(equals + 1);
      key = key.substr(0, equals);
    } else {
      if (key != "config" && setters().count(key) == 0)
        throw OptionsError("unknown option '--" + key + "' (see --help)");
      if (i + 1 >= args.size()) throw OptionsError("option '--" + key + "' needs a value");
      value = args[++i];
    }
    if (key == "config") {
      if (value.empty()) throw OptionsError("option '--config' needs a file path");
      options.config_file = value;
    } else {
      flags.emplace_back(key, value);
    }
  }
  if (options.show_help || options.show_version) return options;
  if (options.config_file) apply_config_file(*options.config_file, options);
  for (const auto& [key, value] : flags) {
    if (setters().count(key) == 0)
      throw OptionsError("unknown option '--" + key + "' (see --help)");
    apply(options, key, value, "option --" + key + ": ");
  }
  return options;
}

std::string usage_text() {
  return R"(Usage: magcald [OPTIONS]
Reads a 3-axis magnetometer through a USB-serial bridge, keeps calibration sessions and serves
them over HTTP (see README.md, "Running magcald").

  --device PATH|sim[:k=v,...]  tty of the bridge (/dev/ttyUSB0, /dev/serial/by-id/..., /dev/magcal-bridge),
                               or the built-in simulated bridge (default: sim; keys as magcal-sim:
                               rate, noise, seed, format, chip, cap, corrupt, garbage, drop, overflow)
  --baud N                     serial speed (default 115200)
  --format F                   auto, binary, ascii, motioncal (default auto)
  --chip C                     hmc5883l or qmc5883l (default hmc5883l)
  --units U                    unit samples are stored and fitted in: ut (default), gauss, mg,
                               or counts (binary frames are converted by their own gain)
  --input-units U              what ascii lines carry: counts (default), ut, gauss or mg
  --listen HOST:PORT           HTTP address (default 127.0.0.1:8750; beyond loopback needs --token-file)
  --token-file FILE            bearer token for the HTTP API (first line of FILE)
  --state-dir DIR              sessions, samples and results (default /var/lib/magcal)
  --reconnect-max SECONDS      cap of the reopen backoff after an unplug (default 2)
  --stale-after SECONDS        no frame for this long marks the device stale (default 2)
  --log-level L                error, warning, notice, info, debug (default info)
  --on-result "PROGRAM ARGS"   run PROGRAM ARGS RESULT_FILE after every fit (no shell; absolute path)
  --on-result-timeout SECONDS  kill the hook after this long (default 10)
  --config FILE                key = value lines with the names above (flags override the file);
                               an [acceptance] section holds the pass/fail limits of /fit and /verify
  --help, --version
)";
}

const char* to_string(LogLevel level) {
  switch (level) {
    case LogLevel::error:
      return "error";
    case LogLevel::warning:
      return "warning";
    case LogLevel::notice:
      return "notice";
    case LogLevel::info:
      return "info";
    case LogLevel::debug:
      return "debug";
  }
  return "info";
}

}  // namespace magcal::daemon
