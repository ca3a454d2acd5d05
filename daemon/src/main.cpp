// magcald: reads a magnetometer through a USB-serial bridge, keeps calibration sessions, fits
// them and serves it all over HTTP. Threads: one runs the Asio io_context (serial reads, the
// simulator, timers, signals); the HTTP server runs its own accept loop and worker pool; the
// live fit (live_fit.hpp) fits the collecting session every 2 s on a thread of its own.
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <optional>
#include <thread>

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>

#include "daemon_service.hpp"
#include "device_reader.hpp"
#include "live_fit.hpp"
#include "log.hpp"
#include "magcal/input/token_file.hpp"
#include "magcal/sim/simulator.hpp"
#include "magcal/web/service.hpp"
#include "options.hpp"
#include "sd_notify.hpp"
#include "serial_port.hpp"
#include "session_store.hpp"
#include "sim_bridge.hpp"
#include "state_dir_guard.hpp"

namespace asio = boost::asio;
using namespace magcal::daemon;

namespace {

// Exit codes: 0 clean stop, 1 runtime failure (device busy, cannot bind), 2 bad configuration.
constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;
// Housekeeping period: flushing samples to disk, session limits, coverage, rate, stale flag.
constexpr std::chrono::milliseconds kTickPeriod{500};
// STATUS= for systemctl status, refreshed this often.
constexpr std::chrono::seconds kStatusPeriod{2};

bool is_sim(const std::string& device) {
  return device == "sim" || device.rfind("sim:", 0) == 0;
}

std::string status_line(const DeviceReader& device, SessionStore& store) {
  const DeviceStatus d = device.status();
  const StoreFigures f = store.figures();
  std::string line =
      "device " + d.path + (d.connected ? (d.stale ? " stale" : " connected") : " disconnected");
  line +=
      f.collecting ? ", collecting " + std::to_string(f.session_samples) + " samples" : ", idle";
  if (!f.storage_ok) line += ", storage failing";
  return line;
}

// Periodic work on the I/O thread.
class Housekeeping {
 public:
  Housekeeping(asio::io_context& io, SessionStore& store, DeviceReader& device)
      : timer_(io), watchdog_timer_(io), store_(store), device_(device) {}

  void start() {
    schedule_tick();
    if (const auto period = sd_watchdog_period()) {
      watchdog_period_ = *period / 2;  // sd_watchdog_enabled(3): ping at half the timeout
      schedule_watchdog();
    }
  }
  void stop() {
    stopped_ = true;
    timer_.cancel();
    watchdog_timer_.cancel();
  }

 private:
  void schedule_tick() {
    if (stopped_) return;
    timer_.expires_after(kTickPeriod);
    timer_.async_wait([this](const boost::system::error_code& error) {
      if (error) return;
      const auto now = std::chrono::steady_clock::now();
      store_.tick(now);
      device_.check_stale();
      if (now - last_status_ >= kStatusPeriod) {
        sd_notify("STATUS=" + status_line(device_, store_));
        last_status_ = now;
      }
      schedule_tick();
    });
  }
  void schedule_watchdog() {
    if (stopped_) return;
    watchdog_timer_.expires_after(watchdog_period_);
    watchdog_timer_.async_wait([this](const boost::system::error_code& error) {
      if (error) return;
      sd_notify("WATCHDOG=1");  // from the event loop: a wedged loop stops the pings
      schedule_watchdog();
    });
  }

  asio::steady_timer timer_;
  asio::steady_timer watchdog_timer_;
  SessionStore& store_;
  DeviceReader& device_;
  std::chrono::microseconds watchdog_period_{0};
  std::chrono::steady_clock::time_point last_status_{};
  bool stopped_ = false;
};

// Whether the options name a token (a file or a systemd credential).
bool names_token(const Options& options) {
  return options.token_file || options.token_credential;
}

// The token the options name, with its warning logged; nullopt (and the reason logged) when
// refused.
std::optional<std::string> load_token(const Options& options) {
  const magcal::input::TokenFile file =
      options.token_credential ? magcal::input::read_token_credential(*options.token_credential)
                               : magcal::input::read_token_file(*options.token_file);
  if (!file.token) {
    log::error(file.error);
    return std::nullopt;
  }
  if (file.warning) log::warning(*file.warning);
  return file.token;
}

std::string joined(const std::vector<std::string>& names) {
  std::string text;
  for (const auto& name : names) text += (text.empty() ? "" : ", ") + name;
  return text;
}

// SIGHUP: the same flags and config file are read again. The keys the option table marks as
// applied on reload (the log level, the token, the hook, the [acceptance] limits) take effect
// at once and are named; every other key that differs from what magcald started with is named in
// one warning and keeps its running value. A bad file changes nothing. `last_read` is the
// configuration the previous reload (or the start) applied.
void reload(const std::vector<std::string>& args, const Options& started, Options& last_read,
            std::optional<magcal::web::HttpServer>& server, DaemonService& service,
            ResultHook& hook) {
  Options fresh;
  try {
    fresh = parse_options(args);
  } catch (const OptionsError& error) {
    log::error(std::string("reload refused, nothing changed: ") + error.what());
    return;
  }
  std::optional<std::string> token;
  if (names_token(started)) {
    if (!names_token(fresh)) {
      log::error("reload refused, nothing changed: the token cannot be removed without a restart");
      return;
    }
    token = load_token(fresh);
    if (!token) {
      log::error("reload refused, nothing changed: the old token stays in use");
      return;
    }
  }
  std::vector<std::string> restart = config_changes(started, fresh).restart;
  if (!names_token(started) && names_token(fresh)) {
    // Whether requests need a token is fixed at start: until a restart, none is required.
    restart.emplace_back(fresh.token_file ? "token-file" : "token-credential");
    fresh.token_file.reset();  // so it is not named as applied
    fresh.token_credential.reset();
  }
  const std::vector<std::string> applied = config_changes(last_read, fresh).applied;
  if (!restart.empty())
    log::warning("reload: " + joined(restart) +
                 (restart.size() == 1 ? " changed and takes" : " changed and take") +
                 " a restart; running with the values magcald started with");
  log::set_level(fresh.log_level);
  if (token && server) server->set_token(*token);
  service.set_acceptance(fresh.acceptance);
  hook.reconfigure(fresh.on_result, fresh.on_result_timeout);
  last_read = std::move(fresh);
  log::notice(std::string("reloaded: log level ") + to_string(last_read.log_level) + "; " +
              (applied.empty() ? "no other change" : "applied " + joined(applied)) +
              (token ? "; token re-read" : ""));
}

// Whether the state dir may be used: only while this daemon holds its lock. A second daemon
// must not rewrite the first one's live session, and one that runs unlocked would write beside
// another (or under one that takes the lock later), so every other outcome is refused (logged).
bool state_dir_usable(const StateDirGuard& guard) {
  if (guard.outcome() == StateDirGuard::Outcome::locked) return true;
  log::error(guard.message());
  return false;
}

// The device as the options name it; start_simulator() points it at the simulator's pty.
DeviceConfig device_config_of(const Options& options) {
  DeviceConfig config;
  config.display_path = options.device;
  config.path = options.device;
  config.baud = options.baud;
  config.format = options.format;
  config.chip = options.chip;
  config.chip_source = options.chip_source;
  config.units = options.units;
  config.input_units = options.input_units;
  config.reconnect_max = options.reconnect_max;
  config.stale_after = options.stale_after;
  return config;
}

// Opens the simulated bridge `--device sim:...` describes into `sim` and points `config` at its
// pty, with the simulator's chip; under --format auto `known_format` becomes the simulator's.
// Returns the exit code when it cannot.
std::optional<int> start_simulator(asio::io_context& io, const Options& options,
                                   std::optional<SimBridge>& sim, DeviceConfig& config,
                                   magcal::protocol::Format& known_format) {
  magcal::sim::SimSpec spec;
  try {
    // --chip is the simulated chip unless the spec names one, so /status, identify and the
    // frames name one chip.
    spec = magcal::sim::parse_sim_spec(options.device, options.chip);
  } catch (const std::invalid_argument& error) {
    log::error(std::string("--device ") + options.device + ": " + error.what());
    return kExitUsage;
  }
  // The reader would decode another format than the simulator sends: every byte refused, the
  // device stale from the start.
  if (options.format != magcal::protocol::Format::automatic &&
      options.format != spec.options.format) {
    const std::string sends = magcal::protocol::to_string(spec.options.format);
    log::error("--device " + options.device + " sends " + sends + " (sim:format=, default " +
               "binary) and --format " + magcal::protocol::to_string(options.format) +
               " reads another format: give --format " + sends +
               " or auto, or sim:format=" + magcal::protocol::to_string(options.format));
    return kExitUsage;
  }
  try {
    sim.emplace(io, spec.options);
  } catch (const std::exception& error) {
    log::error(error.what());
    return kExitFailure;
  }
  config.path = sim->slave_path();
  config.chip = spec.options.chip;
  // A spec naming the chip is the operator's word, as --chip is.
  if (spec.names_chip) config.chip_source = magcal::ChipSource::configured;
  if (known_format == magcal::protocol::Format::automatic) known_format = spec.options.format;
  char rate[32];
  std::snprintf(rate, sizeof rate, "%g", spec.options.rate_hz);
  log::info("simulated bridge on " + sim->slave_path() + " at " + rate + " Hz");
  return std::nullopt;
}

// The rule `magcal decode` refuses by, for the format the stream is known to carry before a
// byte is read; an auto-detected stream meets it at its first sample. False (and the reason
// logged) when refused.
bool units_usable(const Options& options, const DeviceConfig& config,
                  magcal::protocol::Format known_format) {
  if (auto refusal = magcal::protocol::units_refusal(decoder_options(config), known_format)) {
    log::error("--device " + options.device + ": " + *refusal);
    return false;
  }
  return true;
}

magcal::web::ServerOptions server_options_of(const Options& options,
                                             const std::optional<std::string>& token) {
  magcal::web::ServerOptions server_options;
  server_options.host = options.listen_host;
  server_options.port = options.listen_port;
  server_options.token = token;
  server_options.token_ways = kTokenWays;
  server_options.download_stall_timeout = options.download_stall_timeout;
  // One debug line per request; --log-level debug shows them (reloadable, so always made).
  server_options.access_log = true;
  // The HTTP layer's lines obey --log-level like ours (its priorities are syslog's, as ours).
  server_options.log = [](int priority, const std::string& line) {
    log::write(static_cast<LogLevel>(std::clamp(priority, 3, 7)), "http: " + line);
  };
  return server_options;
}

// Creates the server into `server` and binds its port, logging where it listens. Returns the exit
// code when it cannot: a bad --listen is usage, a port taken a runtime failure.
std::optional<int> bind_http(std::optional<magcal::web::HttpServer>& server, DaemonService& service,
                             const Options& options, const std::optional<std::string>& token) {
  int port = 0;
  try {
    server.emplace(service, server_options_of(options, token));
    port = server->bind();
  } catch (const std::invalid_argument& error) {
    log::error(options.listen_given_by + ": " + error.what());
    return kExitUsage;
  } catch (const std::exception& error) {
    log::error(error.what());  // says "cannot listen on HOST:PORT: why" itself
    return kExitFailure;
  }
  const bool ipv6 = options.listen_host.find(':') != std::string::npos;
  log::notice("listening on http://" +
              (ipv6 ? "[" + options.listen_host + "]" : options.listen_host) + ":" +
              std::to_string(port));
  return std::nullopt;
}

// Whether the HTTP thread's serving ended, and whether on its own.
struct HttpFlags {
  std::atomic<bool> stop_requested{false};
  std::atomic<bool> failed{false};
};

std::thread start_http_thread(magcal::web::HttpServer& server, asio::io_context& io,
                              HttpFlags& flags) {
  return std::thread([&server, &io, &flags] {
    try {
      server.serve();
    } catch (const std::exception& error) {
      log::error(std::string("HTTP server failed: ") + error.what());
    }
    // Serving ended on its own (not by stop()): without HTTP the daemon is useless, so it exits
    // with a failure and systemd's Restart=on-failure brings it back.
    if (!flags.stop_requested) {
      flags.failed = true;
      asio::post(io, [&io] { io.stop(); });
    }
  });
}

// What the signal handlers act on, all owned by run() and outliving the event loop.
struct Running {
  asio::io_context& io;
  SessionStore& store;
  DeviceReader& device;
  std::optional<SimBridge>& sim;
  Housekeeping& housekeeping;
  std::optional<magcal::web::HttpServer>& server;
  DaemonService& service;
  ResultHook& hook;
  HttpFlags& http;
};

// SIGTERM and SIGINT stop the daemon, flushing what was read.
void install_stop_signals(asio::signal_set& signals, Running& running) {
  signals.async_wait([&running](const boost::system::error_code& error, int signal_number) {
    if (error) return;
    log::notice(std::string("received ") + (signal_number == SIGTERM ? "SIGTERM" : "SIGINT") +
                "; stopping");
    running.http.stop_requested = true;
    sd_notify("STOPPING=1");
    // Stop reading first, so what is flushed is final; it also ends the commands queued for this
    // thread, whose HTTP workers server->stop() waits for.
    running.device.stop();
    if (running.sim) running.sim->stop();
    running.housekeeping.stop();
    running.store.flush();
    running.server->stop();  // finishes in-flight requests
    running.io.stop();
  });
}

// SIGHUP reloads; the signals a user may send by mistake are noted and change nothing (their
// default action would end the daemon without a flush). Waits again after each one.
void install_reload_signals(asio::signal_set& signals, Running& running,
                            const std::vector<std::string>& args, const Options& started,
                            Options& last_read) {
  signals.async_wait([&signals, &running, &args, &started, &last_read](
                         const boost::system::error_code& error, int signal_number) {
    if (error) return;
    if (signal_number == SIGHUP) {
      sd_notify("RELOADING=1");
      try {
        reload(args, started, last_read, running.server, running.service, running.hook);
      } catch (const std::exception& failure) {
        log::error(std::string("reload failed, nothing changed: ") + failure.what());
      }
      sd_notify("READY=1\nSTATUS=" + status_line(running.device, running.store));
    } else {
      log::notice(std::string("received ") + sigabbrev_np(signal_number) +
                  "; ignored (SIGTERM stops, SIGHUP reloads)");
    }
    install_reload_signals(signals, running, args, started, last_read);
  });
}

int run(const Options& options, const std::vector<std::string>& args) {
  log::set_level(options.log_level);
  std::optional<std::string> token;
  if (names_token(options)) {
    token = load_token(options);
    if (!token) return kExitUsage;
  }
  log::info(std::string("magcald ") + MAGCAL_VERSION + " starting; state dir " + options.state_dir);

  // Before load(): a second daemon must not rewrite the first one's live session.
  const StateDirGuard guard(options.state_dir);
  if (!state_dir_usable(guard)) return kExitFailure;

  asio::io_context io(1);
  SessionStore store(options.state_dir);
  store.load();

  std::optional<SimBridge> sim;
  DeviceConfig device_config = device_config_of(options);
  magcal::protocol::Format known_format = options.format;
  if (is_sim(options.device)) {
    if (auto failed = start_simulator(io, options, sim, device_config, known_format))
      return *failed;
  }
  if (!units_usable(options, device_config, known_format)) return kExitUsage;
  DeviceReader device(io, device_config, store);
  if (auto refused = device.start()) {
    log::error("--device " + *refused + "; --device takes a serial port (/dev/ttyUSB0, " +
               "/dev/serial/by-id/..., /dev/magcal-bridge) or sim[:key=value,...]; a capture " +
               "file goes to `magcal fit` or `magcal decode`");
    return kExitUsage;
  }
  if (sim) sim->start();

  clear_stale_hook_runs(options.state_dir,
                        [&store](std::uint64_t seq) { return store.result_stored(seq); });
  // Declared before the service, so it outlives it; there without a hook too, since a reload
  // may configure one.
  ResultHook hook(options.on_result, options.on_result_timeout, options.state_dir);
  LiveFit live_fit(store, device);  // publishes into the store, which /status reads
  DaemonService service(store, device, token.has_value());
  DeviceRoutes device_routes(device, store, options.state_dir);
  if (sim) device_routes.set_simulator_rate([&sim] { return sim->rate_hz(); });
  service.set_device_routes(&device_routes);
  service.set_acceptance(options.acceptance);
  service.set_result_hook(&hook);
  std::optional<magcal::web::HttpServer> server;
  if (auto failed = bind_http(server, service, options, token)) return *failed;
  HttpFlags http;
  std::thread http_thread = start_http_thread(*server, io, http);

  Housekeeping housekeeping(io, store, device);
  housekeeping.start();
  Running running{io, store, device, sim, housekeeping, server, service, hook, http};
  asio::signal_set stop_signals(io, SIGTERM, SIGINT);
  install_stop_signals(stop_signals, running);
  Options last_read = options;  // what the last reload applied
  asio::signal_set reload_signals(io);
  for (const int signal_number : {SIGHUP, SIGUSR1, SIGUSR2, SIGALRM})
    reload_signals.add(signal_number);
  install_reload_signals(reload_signals, running, args, options, last_read);
  sd_notify("READY=1\nSTATUS=" + status_line(device, store));

  int exit_code = 0;
  try {
    io.run();
  } catch (const std::exception& error) {
    log::error(std::string("event loop failed: ") + error.what());
    exit_code = kExitFailure;
  }
  http.stop_requested = true;
  server->stop();  // no-op after the signal path; otherwise ends serving before the join
  http_thread.join();
  store.flush();
  if (http.failed) exit_code = kExitFailure;
  log::info("stopped");
  return exit_code;
}

}  // namespace

int main(int argc, char** argv) {
  ::signal(SIGPIPE, SIG_IGN);  // a client that goes away must not kill the daemon
  // Until the event loop handles them, the signals a user may send by mistake are ignored
  // rather than fatal (their default action ends the process).
  for (const int signal_number : {SIGHUP, SIGUSR1, SIGUSR2, SIGALRM})
    ::signal(signal_number, SIG_IGN);
  const std::vector<std::string> args(argv + 1, argv + argc);
  Options options;
  try {
    options = parse_options(args);
  } catch (const ConfigFileError& error) {
    std::fprintf(stderr, "<3>magcald: %s\n", error.what());
    return kExitUsage;
  } catch (const OptionsError& error) {
    std::fprintf(stderr, "<3>magcald: %s\n<3>%s\n<3>`magcald --help` lists the options.\n",
                 error.what(), usage_line());
    return kExitUsage;
  }
  if (options.show_help) {
    std::cout << usage_text();
    return 0;
  }
  if (options.show_version) {
    std::cout << "magcald " << MAGCAL_VERSION << '\n';
    return 0;
  }
  try {
    return run(options, args);
  } catch (const std::exception& error) {
    log::error(std::string("fatal: ") + error.what());
    return kExitFailure;
  }
}
