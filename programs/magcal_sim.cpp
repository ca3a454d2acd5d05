// magcal-sim: plays a bridge with a magnetometer inside a device turned by hand. Writes the
// frames BridgeSimulator makes to stdout, a file, a tty (--output) or a fresh pty (--pty).
//
// Writing policy (a tty/pty is where the daemon reads):
//  - A full buffer (nobody reading, or reading slowly) blocks the sim in poll() -- backpressure,
//    as a USB CDC bridge gets when the host does not read. It never spins.
//  - --pty keeps its own slave descriptor open, so a reader may close and reopen the pty (a
//    daemon restart) without the sim seeing EIO; after the last frame it waits until the
//    reader has taken every byte (up to --linger seconds) before closing the pty.
//  - EIO on an --output tty (a hangup) is waited out: retry every 200 ms, one message.
//  - EPIPE (stdout's reader is gone): exit 0 quietly, like a producer in a pipeline.
//  - Binary frames to a terminal on stdout: refused, exit 2 (--output or --pty instead).
//  - SIGINT/SIGTERM: stop after the current write, flush --samples-out, exit 0.
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "magcal/cli/option_table.hpp"
#include "magcal/input/sample_file.hpp"
#include "magcal/motioncal_format.hpp"
#include "magcal/protocol/command.hpp"
#include "magcal/protocol/decoder.hpp"
#include "magcal/sim/option_table.hpp"
#include "magcal/sim/simulator.hpp"

namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_signal(int) {
  g_stop = 1;
}

constexpr const char* kUsageLine = "usage: magcal-sim [options]";

[[noreturn]] void usage_error(const std::string& message) {
  magcal::cli::print_usage_error(stderr, "magcal-sim", kUsageLine, message);
  std::exit(2);
}

double parse_number(const std::string& text) {
  char* end = nullptr;
  errno = 0;
  const double value = std::strtod(text.c_str(), &end);
  if (end == text.c_str() || *end != '\0' || errno != 0)
    throw std::invalid_argument("is not a number");
  return value;
}

// What the command line sets: the simulator's options and where its frames go.
struct SimCommand {
  magcal::sim::SimSettings sim;  // set by the simulator's rows (sim::sim_option_table) and --faults
  std::string output_path, samples_path;
  bool use_pty = false;
  double linger_s = 10;
  bool help = false;
  bool version = false;
};

// magcal-sim's own options; the simulator's come from sim::sim_option_table, as the daemon's
// `--device sim:...` reads them. The parser and --help both come from the two tables.
const std::vector<magcal::cli::Option<SimCommand>>& program_options() {
  using O = SimCommand;
  using V = const std::string&;
  static const std::vector<magcal::cli::Option<O>> table = {
      {{"faults", "corrupt=P,garbage=P,drop=P,overflow=P", "",
        "the four fault probabilities above in one option"},
       [](O& o, V v) {
         try {
           o.sim.options.faults = magcal::sim::parse_faults(v);
         } catch (const std::invalid_argument& e) {
           throw magcal::cli::UsageError(e.what());
         }
       }},
      {{"output", "PATH", "stdout", "write to a file or tty (a tty is set raw)"},
       [](O& o, V v) { o.output_path = v; }},
      {{"pty", "", "",
        "create a pseudo-tty, print its path as the first line on stdout, then write the "
        "frames to it"},
       [](O& o, V) { o.use_pty = true; }},
      {{"linger", "SECONDS", "10",
        "with --pty, after the last frame, wait up to this long for the reader to take every "
        "byte"},
       [](O& o, V v) { o.linger_s = parse_number(v); }},
      {{"samples-out", "FILE", "",
        "for each frame, 'x y z 1' (intact) or 'x y z 0', after a chip line and a header "
        "naming the unit: magcal fit reads it as it is"},
       [](O& o, V v) { o.samples_path = v; }},
      {{"help", "", "", "this text"}, [](O& o, V) { o.help = true; }},
      {{"version", "", "", "the version"}, [](O& o, V) { o.version = true; }},
  };
  return table;
}

std::vector<const magcal::cli::OptionText*> all_rows() {
  std::vector<const magcal::cli::OptionText*> rows =
      magcal::cli::rows_of(magcal::sim::sim_option_table());
  for (const magcal::cli::OptionText* row : magcal::cli::rows_of(program_options()))
    rows.push_back(row);
  return rows;
}

// Applies the command line in its order: a row of the simulator's table to `command.sim`, one
// of magcal-sim's own to `command`. Throws cli::UsageError.
void parse_command_line(int argc, char** argv, SimCommand& command) {
  namespace cli = magcal::cli;
  const auto& sim_rows = magcal::sim::sim_option_table();
  const auto& own_rows = program_options();
  const cli::Tokens tokens =
      cli::tokenize(std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc), all_rows());
  if (!tokens.operands.empty())
    throw cli::UsageError("unexpected argument '" + tokens.operands.front() + "'");
  for (const cli::Given& given : tokens.given) {
    if (given.row < sim_rows.size())
      cli::apply(sim_rows[given.row], given.value, command.sim);
    else
      cli::apply(own_rows[given.row - sim_rows.size()], given.value, command);
  }
}

void print_help() {
  const std::string text =
      std::string(kUsageLine) +
      "\n\n"
      "Plays a USB-serial bridge with a magnetometer inside a device turned by hand.\n"
      "\n"
      "options:\n" +
      magcal::cli::options_help(all_rows()) +
      "\n"
      "A reader that stops reading makes magcal-sim wait (backpressure, no busy loop); a tty that\n"
      "hangs up (EIO) is retried every 200 ms; a closed stdout pipe ends it quietly.\n"
      "Binary frames are not written to a terminal on stdout, whose line discipline would\n"
      "change them (exit 2): --output PATH sets a serial port raw, --pty makes one.\n"
      "SIGINT/SIGTERM end it cleanly (exit 0); --samples-out then lists the frames written.\n";
  std::fputs(text.c_str(), stdout);
}

void set_raw(int fd) {
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) return;
  cfmakeraw(&tio);
  tcsetattr(fd, TCSANOW, &tio);
}

enum class WriteResult { ok, stopped, reader_gone };

// Writes all of [data, data+size) to fd, waiting (never spinning) while it cannot take more.
WriteResult write_all(int fd, const std::uint8_t* data, std::size_t size) {
  bool told_eio = false;
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n > 0) {
      data += n;
      size -= static_cast<std::size_t>(n);
      continue;
    }
    if (g_stop) return WriteResult::stopped;
    if (n < 0 && errno == EINTR) continue;
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      pollfd p{fd, POLLOUT, 0};
      ::poll(&p, 1, 200);
      continue;
    }
    if (n < 0 && errno == EPIPE) return WriteResult::reader_gone;
    if (n < 0 && errno == EIO) {
      if (!told_eio) {
        std::fputs("magcal-sim: the tty hung up; waiting for it to come back\n", stderr);
        told_eio = true;
      }
      ::usleep(200000);
      continue;
    }
    std::fprintf(stderr, "magcal-sim: write: %s\n", std::strerror(errno));
    std::exit(1);
  }
  return WriteResult::ok;
}

// --pty: waits until the reader has taken every byte from the slave's input queue.
void wait_for_reader(int slave_fd, double linger_s) {
  const int steps = static_cast<int>(linger_s * 50);
  int empty_in_a_row = 0;
  for (int i = 0; i < steps && !g_stop; ++i) {
    int queued = 0;
    if (::ioctl(slave_fd, FIONREAD, &queued) != 0) return;
    // Bytes can sit in the tty layer a moment before they are counted: require two empty looks.
    empty_in_a_row = queued == 0 ? empty_in_a_row + 1 : 0;
    if (empty_in_a_row >= 3) return;
    ::usleep(20000);
  }
}

timespec add_seconds(timespec t, double seconds) {
  const auto whole = static_cast<time_t>(seconds);
  t.tv_sec += whole;
  t.tv_nsec += static_cast<long>((seconds - static_cast<double>(whole)) * 1e9);
  while (t.tv_nsec >= 1000000000L) {
    t.tv_nsec -= 1000000000L;
    ++t.tv_sec;
  }
  return t;
}

// --samples-out's unit: counts as the chip reads them, or uT for motioncal, whose frames carry
// 0.1 uT integers that magcal decode and magcal fit read in uT.
struct SamplesUnit {
  magcal::Unit unit;
  double per_unit;  // what a frame carries per unit
};
SamplesUnit samples_unit(const magcal::sim::SimOptions& options) {
  if (options.format == magcal::protocol::Format::motioncal)
    return {magcal::Unit::microtesla, magcal::kMotionCalRawPerMicrotesla};
  return {magcal::Unit::counts, 1};
}

// What --samples-out writes before its lines, so that `magcal fit FILE` reads it as it is: the
// chip line magcald's GET /samples writes (the chip picks the overflow marker and the exports'
// frame), then a header whose x_U, y_U, z_U names pick the columns and fix their unit.
std::string samples_head(const magcal::sim::SimOptions& options) {
  const magcal::Unit unit = samples_unit(options).unit;
  return magcal::input::chip_comment_line(magcal::protocol::to_string(options.chip),
                                          magcal::ChipSource::device) +
         magcal::axis_column_name(0, unit) + " " + magcal::axis_column_name(1, unit) + " " +
         magcal::axis_column_name(2, unit) + " intact\n";
}

}  // namespace

int main(int argc, char** argv) {
  using namespace magcal;
  SimCommand given;  // the command line
  try {
    parse_command_line(argc, argv, given);
  } catch (const cli::UsageError& error) {
    usage_error(error.what());
  }
  if (given.help) {
    print_help();
    return 0;
  }
  if (given.version) {
    std::printf("magcal-sim %s\n", MAGCAL_VERSION);
    return 0;
  }
  const std::string& output_path = given.output_path;
  const std::string& samples_path = given.samples_path;
  const bool use_pty = given.use_pty;
  const double linger_s = given.linger_s;
  if (use_pty && !output_path.empty()) usage_error("--pty and --output exclude each other");
  if (!(linger_s >= 0)) usage_error("--linger must be >= 0");

  std::unique_ptr<sim::BridgeSimulator> simulator;
  try {
    simulator = std::make_unique<sim::BridgeSimulator>(sim::finish(given.sim));
  } catch (const std::invalid_argument& e) {
    usage_error(e.what());
  }
  const sim::SimOptions options = simulator->options();  // as started (commands change rates)

  struct sigaction action {};
  action.sa_handler = on_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  int fd = STDOUT_FILENO;
  int pty_slave = -1;
  if (use_pty) {
    int master = -1;
    char slave_name[256] = {};
    if (::openpty(&master, &pty_slave, slave_name, nullptr, nullptr) != 0) {
      std::fprintf(stderr, "magcal-sim: openpty: %s\n", std::strerror(errno));
      return 1;
    }
    set_raw(pty_slave);
    ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
    fd = master;
    std::printf("%s\n", slave_name);
    std::fflush(stdout);
  } else if (!output_path.empty()) {
    fd = ::open(output_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_NOCTTY | O_CLOEXEC, 0644);
    if (fd < 0) {
      std::fprintf(stderr, "magcal-sim: cannot open '%s': %s\n", output_path.c_str(),
                   std::strerror(errno));
      return 1;
    }
    if (::isatty(fd)) set_raw(fd);
  } else if (options.format == protocol::Format::binary && ::isatty(STDOUT_FILENO)) {
    // Refused rather than set raw: a tty on stdout is most often the user's own terminal, which
    // raw mode would leave unusable and binary frames would fill with noise; and cooked, its line
    // discipline turns every 0x0A into 0D 0A, so no frame would arrive whole. --output names a
    // serial port on purpose, and sets it raw.
    usage_error(
        "stdout is a terminal, whose line discipline would corrupt binary frames; write to a "
        "serial port with --output PATH (set raw), create one with --pty, or redirect stdout to "
        "a file or a pipe");
  }

  std::FILE* samples_out = nullptr;
  if (!samples_path.empty()) {
    samples_out = std::fopen(samples_path.c_str(), "w");
    if (samples_out == nullptr) {
      std::fprintf(stderr, "magcal-sim: cannot open '%s': %s\n", samples_path.c_str(),
                   std::strerror(errno));
      return 1;
    }
    const std::string head = samples_head(options);
    std::fputs(head.c_str(), samples_out);
  }

  // As fast as possible: batch frames into big writes. Paced: one write per frame, on time.
  const bool paced = options.rate_hz > 0;
  const std::size_t batch_bytes = paced ? 1 : 64 * 1024;
  std::vector<std::uint8_t> bytes;
  bytes.reserve(batch_bytes + 256);
  timespec start{};
  clock_gettime(CLOCK_MONOTONIC, &start);
  std::uint64_t frame_index = 0;
  std::string pending_samples;
  // With --pty the host may send commands (protocol/FORMAT.md): read from the master before
  // each frame, answered in the same stream. A rate change restarts the pacing at the new rate;
  // while streaming is stopped only the answers go out.
  protocol::CommandParser commands;
  std::uint64_t paced_from = 0;  // frame_index where the current rate's pacing began
  double paced_rate_hz = options.rate_hz;
  while (!g_stop && (!options.count || frame_index < *options.count)) {
    if (paced) {
      const timespec due =
          add_seconds(start, static_cast<double>(frame_index - paced_from) / paced_rate_hz);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &due, nullptr) == EINTR && !g_stop) {
      }
      if (g_stop) break;
    }
    if (use_pty) {
      std::uint8_t in[256];
      std::vector<protocol::CommandFrame> frames;
      ssize_t n = 0;
      while ((n = ::read(fd, in, sizeof in)) > 0)
        commands.feed(in, static_cast<std::size_t>(n), frames);
      for (const protocol::CommandFrame& command : frames) simulator->command(command, bytes);
      if (paced && simulator->options().rate_hz != paced_rate_hz &&
          simulator->options().rate_hz > 0) {
        paced_rate_hz = simulator->options().rate_hz;
        paced_from = frame_index;
        clock_gettime(CLOCK_MONOTONIC, &start);
      }
      if (!simulator->streaming()) {
        if (!bytes.empty() && write_all(fd, bytes.data(), bytes.size()) != WriteResult::ok) break;
        bytes.clear();
        // Stopped: no frame is owed; wait for the next command (at most a frame period, so a
        // signal is seen soon).
        pollfd readable{fd, POLLIN, 0};
        ::poll(&readable, 1, paced ? std::max(1, static_cast<int>(1000 / paced_rate_hz)) : 2);
        paced_from = frame_index;
        clock_gettime(CLOCK_MONOTONIC, &start);
        continue;
      }
    }
    const sim::EmittedFrame frame = simulator->next_frame(bytes);
    ++frame_index;
    if (samples_out != nullptr) {
      // The shortest text that reads back as the same double: -42.2, not -42.200000000000003.
      const double per_unit = samples_unit(options).per_unit;
      char line[128];
      char* end = line;
      for (const double value : {frame.x, frame.y, frame.z}) {
        end = std::to_chars(end, line + sizeof line, value / per_unit).ptr;
        *end++ = ' ';
      }
      *end++ = frame.intact ? '1' : '0';
      *end++ = '\n';
      pending_samples.append(line, static_cast<std::size_t>(end - line));
    }
    const bool last = options.count && frame_index == *options.count;
    if (bytes.size() >= batch_bytes || last) {
      const WriteResult result = write_all(fd, bytes.data(), bytes.size());
      bytes.clear();
      if (result == WriteResult::reader_gone) break;
      if (result == WriteResult::stopped) break;
      // --samples-out lists the frames that were written (an interrupted batch is not).
      if (samples_out != nullptr) {
        std::fwrite(pending_samples.data(), 1, pending_samples.size(), samples_out);
        pending_samples.clear();
      }
    }
  }
  if (samples_out != nullptr && std::fclose(samples_out) != 0) {
    std::fprintf(stderr, "magcal-sim: writing '%s' failed\n", samples_path.c_str());
    return 1;
  }
  if (use_pty) {
    if (!g_stop) wait_for_reader(pty_slave, linger_s);
    ::close(pty_slave);
    ::close(fd);
  } else if (fd != STDOUT_FILENO) {
    ::close(fd);
  }
  return 0;
}
